# @package _global_
# Haptic-window ablation: the last 4 frames of the wrench stream (the paper sweeps 1, 2, 4, 6, 10;
# `ablation=window` on the command line runs all five).
ablation:
  name: window_4
  label: window k = 4  # its name in figures and tables
env:
  haptics:
    window: 4
