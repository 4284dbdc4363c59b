# @package _global_
# No haptics: observations carry `state` only (the `haptics` key is gone, not zeroed).
ablation:
  name: haptic
env:
  haptics:
    enabled: false
