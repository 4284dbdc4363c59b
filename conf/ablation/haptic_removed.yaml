# @package _global_
# No haptics, the key removed: observations carry `state` only, and CG-THWM falls back to TD-MPC2's
# encoder (a smaller network: this changes capacity as well as input; ablation=haptic does not).
ablation:
  name: haptic_removed
  label: w/o haptics (removed)    # its name in figures and tables
env:
  haptics:
    enabled: false
