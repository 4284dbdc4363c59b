# The paper's budget (Table I): 5M interaction steps, needs GPUs.
name: paper
total_steps: 5000000
eval_every: 50000
eval_episodes: 20
video_every: 10            # every 10th evaluation is filmed (its first episode), and the last
method_overrides: {}
curriculum_overrides: {}
