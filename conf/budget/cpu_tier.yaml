# The CPU insertion tier (env=insertion, README "CPU tier"): 10k steps a run, every method under
# 45 min on one core (torch_threads=1). The world models keep their structure at model size 1 with
# a smaller search (64 samples x 3 iterations instead of 512 x 6) and batches of 64; SAC and PPO
# keep their defaults but for the warm-up and rollout lengths, which scale with the budget.
name: cpu_tier
total_steps: 10000
eval_every: 2000
eval_episodes: 4           # per tier: 12 evaluation episodes of 60 steps
video_every: 1             # every evaluation is filmed (its first episode; ~0.2 s a frame on lavapipe)
method_overrides:
  sac: {learning_starts: 1000}
  ppo: {n_steps: 1200, batch_size: 60}  # 20 episodes a rollout, 20 minibatches of one episode
  cgthwm: {haptic_dim: 64}  # and TD-MPC2's values below
  tdmpc2: {model_size: 1, seed_steps: 1000, iterations: 3, num_samples: 64, num_elites: 8, num_pi_trajs: 4,
           batch_size: 64}
  tdmpc: {seed_steps: 1000, iterations: 3, num_samples: 64, num_elites: 8, batch_size: 64}
# stages that fit in 10k steps (~165 episodes): short dwell, few recurring configurations
curriculum_overrides: {dwell_steps: 1500, smoothing_steps: 1000, configurations_per_bucket: 30,
                       episodes_per_evaluation: 5}
