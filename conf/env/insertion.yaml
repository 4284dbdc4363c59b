# ComplexPegInsertion-v1: the insertion phase of ComplexPegHole-v1 alone, the CPU-scale tier
# (platform/tasks/complex_peg_hole/insertion.py; each value's reason: docs/cpu_tier.md). The peg starts
# in the closed gripper, its head `standoff` before the opening, off the axis; the curriculum's
# perturbation intervals scale the offsets below, its tiers pick the objects. The state adds the
# controller's target and 28 insertion features to ComplexPegHole-v1's; the haptics are the same.
defaults:
  - complex_peg_hole
  - _self_

name: insertion
id: ComplexPegInsertion-v1
control_mode: pd_ee_target_delta_pose   # the target accumulates: a zero action holds the peg where it is
max_episode_steps: 60      # 3 s at 20 Hz
task_kwargs:
  tier: null               # all tiers, so the curriculum can pick one; evaluation reports each (hard: 0.5-1 mm)
  dataset_size: 3000       # objects in the in-memory table
  standoff: 0.002          # m between the peg head and the opening at the start
  max_offset: 0.005        # m: the head's lateral offset from the hole axis at perturbation 1, per axis
  max_tilt_deg: 2.5        # the peg axis' tilt from the hole axis at perturbation 1, per axis
  max_roll_deg: 5.0        # the section's roll away from the hole's at perturbation 1 (non-circular sections)
  tool_frame: peg_head     # the frame actions move and turn: peg_head (a tool frame at the peg's tip) | tcp
  pos_scale: 0.005         # m the target moves per control step at action 1 (ManiSkill: 0.1)
  rot_scale: 0.01          # rad the target turns per control step at action 1 (ManiSkill: 0.1)
  max_lead: 0.01           # m the target may lead the measured TCP (x the arm's stiffness: the most it can push)
  max_lead_rad: 0.05       # rad the target's orientation may lead the TCP's
  success_bonus: 3.0       # reward per step while inserted beyond the shaped terms' 1
