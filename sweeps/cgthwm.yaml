# @package hydra.sweeper.params
# CG-THWM's search space (agents/cgthwm.py): TD-MPC2's searched values (sweeps/tdmpc2.yaml gives
# their reasons) and the width of the haptic encoder, the one new network of the paper's method.
method.lr: tag(log, interval(1.0e-4, 1.0e-3))              # TD-MPC2's 3e-4
method.horizon: choice(3, 5)
method.entropy_coef: tag(log, interval(1.0e-5, 1.0e-3))
method.consistency_coef: choice(10, 20, 40)
method.haptic_dim: choice(64, 128, 256)                    # 128 by default: per-frame embedding and attention width
