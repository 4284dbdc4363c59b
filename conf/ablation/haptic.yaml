# @package _global_
# No haptics: observations carry `state` only (the `haptics` key is gone, not zeroed).
ablation:
  name: haptic
  label: w/o haptics    # its name in figures and tables
env:
  haptics:
    enabled: false
