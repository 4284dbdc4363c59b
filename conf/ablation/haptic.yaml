# @package _global_
# No haptic signal: the `haptics` window is there and all zeros, so the network is the same (same
# parameter count) and only the signal is gone. ablation=haptic_removed drops the key instead.
ablation:
  name: haptic
  label: w/o haptics    # its name in figures and tables
env:
  haptics:
    zeroed: true
