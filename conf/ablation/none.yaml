# @package _global_
# The full method, nothing removed.
ablation:
  name: none
