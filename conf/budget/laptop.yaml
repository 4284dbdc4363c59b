# A laptop evening on CPU: long enough for learning curves to move on PegInsertionSide-v1.
name: laptop
total_steps: 100000
eval_every: 5000
eval_episodes: 10
video_every: 5             # every 5th evaluation is filmed (its first episode), and the last
method_overrides: {}
# stages that fit in 100k steps; ~1,000 episodes, so fewer configurations for each to recur
curriculum_overrides: {dwell_steps: 10000, smoothing_steps: 5000, configurations_per_bucket: 100}
