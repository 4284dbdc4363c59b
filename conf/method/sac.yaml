# Soft Actor-Critic (Haarnoja et al. 2018), stable-baselines3 networks and update,
# driven step by step by the platform loop.
name: sac
learning_rate: 3.0e-4      # Adam, actor and critics
buffer_size: 1000000       # transitions kept
learning_starts: 5000      # uniform random actions before the first update
batch_size: 256
gamma: 0.99
tau: 0.005                 # Polyak coefficient of the target critics
ent_coef: auto             # entropy temperature, tuned towards -dim(A)
gradient_steps: 1          # updates per env step
net_arch: [256, 256]       # hidden layers of actor and critics
normalize_obs: true        # running mean/std of observations, clipped at 10 std (SB3's VecNormalize; RL Zoo's robotics settings)
