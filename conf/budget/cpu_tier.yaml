# The CPU insertion tier (env=insertion, docs/cpu_tier.md): 16k steps a run, and the five claim
# variants x 5 seeds of +experiment=cpu_claims in ~2 h on 2 cores (two jobs at a time, one thread each).
# The world models keep TD-MPC2's structure at model size 1 with narrower layers (encoder, hidden, latent
# 128 / 256 / 64 instead of 256 / 384 / 128: a step costs ~45 ms instead of ~75), a 64-sample, 3-iteration search (the paper's:
# 512 x 6) and batches of 64 (256); SAC and PPO keep their defaults but for the warm-up and rollout
# lengths, which scale with the budget.
name: cpu_tier
total_steps: 16000
eval_every: 4000
eval_episodes: 5           # per tier: 15 evaluation episodes of 60 steps
video_every: 0             # off: lavapipe renders ~0.2 s a frame; budget.video_every=1 films every evaluation
method_overrides:
  sac: {learning_starts: 1000}
  ppo: {n_steps: 1200, batch_size: 60}  # 20 episodes a rollout, 20 minibatches of one episode
  cgthwm: {haptic_dim: 64}  # and TD-MPC2's values below
  tdmpc2: {model_size: 1, enc_dim: 128, mlp_dim: 256, latent_dim: 64, seed_steps: 1000, iterations: 3,
           num_samples: 64, num_elites: 8, num_pi_trajs: 4, batch_size: 64}
  tdmpc: {seed_steps: 1000, iterations: 3, num_samples: 64, num_elites: 8, batch_size: 64}
  demo3: {handover_steps: 8000}  # DEMO³'s hand-over from the clone over half the budget
# stages that fit in 16k steps (~265 episodes): short dwell, few recurring configurations
curriculum_overrides: {dwell_steps: 2000, smoothing_steps: 1000, configurations_per_bucket: 30,
                       episodes_per_evaluation: 5}
