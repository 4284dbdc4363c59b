# ManiSkill3 PushCube-v1: push a cube onto a goal region. Learns on CPU within an hour, which
# makes it the learning benchmark of the world-model agents (README: "Learning on CPU").
defaults:
  - peg_insertion_side     # the same interface, rates and control mode
  - _self_

name: push_cube
id: PushCube-v1
max_episode_steps: 50      # ManiSkill's default for PushCube-v1
num_stages: null           # no stage indicators in info: DEMO³ cannot run here
finger_coupling: tendon    # ManiSkill's Panda as shipped (the drives variant exists on the peg tasks only)
haptics:
  enabled: false           # a push, not a contact-rich insertion: state only
