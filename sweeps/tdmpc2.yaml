# @package hydra.sweeper.params
# TD-MPC2's search space (agents/tdmpc2.py). Hansen et al. 2024 use one set of values for all 104
# tasks, so only the loss and optimiser values they ablate are searched, around those values; the
# planner's search (samples, iterations) stays fixed: it sets the compute, not the interaction budget.
method.lr: tag(log, interval(1.0e-4, 1.0e-3))              # 3e-4 in the paper
method.horizon: choice(3, 5)                               # 3 in the paper; its ablation also tried longer horizons
method.entropy_coef: tag(log, interval(1.0e-5, 1.0e-3))    # 1e-4 in the paper
method.consistency_coef: choice(10, 20, 40)                # 20 in the paper
method.rho: interval(0.3, 0.7)                             # 0.5 in the paper; weight of later steps of the horizon
