# @package hydra.sweeper.params
# TD-MPC's search space (agents/tdmpc.py). Centres: Hansen, Wang and Su 2022, Table 3.
method.lr: tag(log, interval(3.0e-4, 3.0e-3))              # 1e-3 in the paper
method.horizon: choice(3, 5)                               # 5 in the paper (reached over the horizon schedule)
method.consistency_coef: choice(1, 2, 4)                   # 2 in the paper
method.reward_coef: choice(0.25, 0.5, 1.0)                 # 0.5 in the paper
method.mixture_coef: interval(0.0, 0.1)                    # 0.05 in the paper: share of policy-prior sequences
