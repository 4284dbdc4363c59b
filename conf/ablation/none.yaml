# @package _global_
# The full method, nothing removed.
ablation:
  name: none
  label: full method    # its name in figures and tables
