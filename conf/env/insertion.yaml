# ComplexPegInsertion-v1: the insertion phase of ComplexPegHole-v1 alone, the CPU-scale tier
# (platform/tasks/complex_peg_hole/insertion.py). The peg starts in the closed gripper, its head
# `standoff` before the opening, off the axis; the curriculum's perturbation intervals scale the
# offsets below, its tiers pick the objects. Same observation dict and haptics as ComplexPegHole-v1.
defaults:
  - complex_peg_hole
  - _self_

name: insertion
id: ComplexPegInsertion-v1
max_episode_steps: 60      # 3 s at 20 Hz: the head travels 9-13 cm (standoff plus the depth success asks)
task_kwargs:
  tier: null               # all tiers, so the curriculum can pick one; evaluation reports each (hard: 0.5-1 mm)
  dataset_size: 3000       # objects in the in-memory table
  standoff: 0.02           # m between the peg head and the opening at the start
  max_offset: 0.01         # m: the head's lateral offset from the hole axis at perturbation 1, per axis
  max_tilt_deg: 5.0        # the peg axis' tilt from the hole axis at perturbation 1, per axis
  max_roll_deg: 10.0       # the section's roll away from the hole's at perturbation 1 (non-circular sections)
  pos_scale: 0.02          # m of TCP target per control step at action 1 (ManiSkill: 0.1); the arm gets ~35 % of it
  rot_scale: 0.05          # rad the TCP turns per control step at action 1 (ManiSkill's default 0.1)
