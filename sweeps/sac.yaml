# @package hydra.sweeper.params
# SAC's search space (agents/sac.py, SB3). Centres: Haarnoja et al. 2018, Table 1 (also SB3's
# defaults); widths: about an order of magnitude, as RL Zoo's SAC sampler searches.
method.learning_rate: tag(log, interval(1.0e-4, 1.0e-3))  # 3e-4 in the paper, for actor and critics alike
method.batch_size: choice(64, 128, 256, 512)               # 256 in the paper; smaller batches update more per second on CPU
method.tau: tag(log, interval(1.0e-3, 2.0e-2))             # 0.005 in the paper; target-critic speed
method.gamma: choice(0.95, 0.98, 0.99)                     # 100-step episodes: effective horizons of 20 to 100 steps
method.gradient_steps: choice(1, 2)                        # updates per env step (the update-to-data ratio)
