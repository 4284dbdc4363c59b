# @package hydra.sweeper.params
# PPO's search space (agents/sb3.py). Centres: Schulman et al. 2017's MuJoCo values (SB3's
# defaults); choices: RL Zoo's PPO sampler, trimmed so that batch_size <= n_steps always holds.
method.learning_rate: tag(log, interval(1.0e-5, 1.0e-3))  # 3e-4 in the paper
method.n_steps: choice(256, 512, 1024, 2048)               # 2048 in the paper; shorter rollouts for small budgets
method.batch_size: choice(32, 64, 128)                     # 64 in the paper
method.n_epochs: choice(5, 10, 20)                         # 10 in the paper
method.gae_lambda: interval(0.9, 0.99)                     # 0.95 in the paper
method.clip_range: choice(0.1, 0.2, 0.3)                   # 0.2 in the paper
method.ent_coef: choice(0.0, 0.001, 0.01)                  # 0 in the paper; a little entropy helps sparse-ish rewards
