# DEMO³ (López Escoriza et al., 2025), agents/demo3.py: MoDem's parts with a constant demo share,
# the best clone, a gradual hand-over from the clone to the planner, and a stage reward densified
# by one discriminator per stage (the env's dense reward is not used).
defaults:
  - modem                  # demos, cloning and replay values, each commented there
  - _self_

name: demo3
bc_validation_every: 100   # keep the clone with the lowest action error on a held-out demo
demo_fraction: [0.5, 0.5, 0]   # half of every batch from the demos, throughout
handover_steps: 30000      # the clone acts with probability (30k - step) / 30k (DEMO³ on ManiSkill)
num_stages: ${env.num_stages}  # stages before success in info["stage"] (peg tasks: grasped, aligned, then inserted)
disc_dim: 32               # hidden width of each stage's discriminator
disc_lr: 3.0e-4            # Adam, discriminators
reward_learning: discriminator # discriminator: the paper's dense stage reward | stage_only: the stage count alone,
                           # as the released code behaves (its discriminators never switch on)
