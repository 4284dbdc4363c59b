# Proximal Policy Optimization (Schulman et al. 2017), stable-baselines3 networks
# and update, rollouts collected by the platform loop.
name: ppo
learning_rate: 3.0e-4
n_steps: 2048              # env steps per rollout before an update
batch_size: 64             # minibatch size
n_epochs: 10               # passes over each rollout
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
net_arch: [256, 256]       # hidden layers of policy and value networks
normalize_obs: true        # running mean/std of observations, clipped at 10 std (SB3's VecNormalize; RL Zoo's robotics settings)
