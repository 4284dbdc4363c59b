# @package _global_
# No contact-geometry curriculum: every training episode samples the full target distribution
# (all objects, the original's perturbation ranges) into one replay buffer.
ablation:
  name: curriculum
curriculum:
  enabled: false
