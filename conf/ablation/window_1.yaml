# @package _global_
# Haptic-window ablation: the last 1 frames of the wrench stream (the paper sweeps 1, 2, 4, 6, 10;
# `ablation=window` on the command line runs all five).
ablation:
  name: window_1
  label: window k = 1 (single frame)  # its name in figures and tables
env:
  haptics:
    window: 1
