# ManiSkill3 PushCube-v1: push a cube onto a goal region. Learns on CPU within an hour, which
# makes it the learning benchmark of the world-model agents (docs/benchmarks.md "Learning on PushCube-v1"), and,
# with its scripted expert and stages, of the demonstration methods (MoDem, DEMO³).
defaults:
  - peg_insertion_side     # the same interface, rates and control mode
  - _self_

name: push_cube
id: PushCube-v1
max_episode_steps: 50      # ManiSkill's default for PushCube-v1
num_stages: 2              # info["stage"]: 0, 1 behind the cube at the push pose, 2 in the goal (platform/tasks/push_cube.py)
finger_coupling: tendon    # ManiSkill's Panda as shipped (the drives variant exists on the peg tasks only)
haptics:
  enabled: false           # a push, not a contact-rich insertion: state only
