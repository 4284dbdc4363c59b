# PointMass-v0 (platform/tasks/point_mass.py): a built-in toy task for fast learning tests.
name: point_mass
id: PointMass-v0
max_episode_steps: 50
eval_seed: 1000000         # evaluation episode i resets with seed eval_seed + i
