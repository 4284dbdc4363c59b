# @package _global_
# No contact-geometry curriculum: every training episode samples the full target distribution
# (all objects, the original's perturbation ranges) into one replay buffer.
ablation:
  name: curriculum
  label: w/o curriculum    # its name in figures and tables
curriculum:
  enabled: false
