# PointMass-v0 (platform/tasks/point_mass.py): a built-in toy task for fast learning tests.
name: point_mass
id: PointMass-v0
max_episode_steps: 50
reward_mode: dense         # dense: 1 - tanh(4 d) | sparse: 1 at the goal, else 0
num_stages: 2              # info["stage"]: 0, 1 within 0.3 of the goal, 2 at the goal (success)
eval_seed: 1000000         # evaluation episode i resets with seed eval_seed + i
