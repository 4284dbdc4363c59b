# The paper's budget for PegInsertionSide-v1 (Fig. 5): 1M interaction steps, needs GPUs.
defaults:
  - paper
  - _self_

name: paper_1m
total_steps: 1000000
