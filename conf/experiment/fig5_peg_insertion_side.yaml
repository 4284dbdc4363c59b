# @package _global_
# Fig. 5 of the paper: the seven methods on the original PegInsertionSide-v1 (a sanity check the
# paper finds saturated), 5 seeds, 1M interaction steps (budget=paper_1m).
defaults:
  - override /env: peg_insertion_side
  - override /budget: paper_1m

experiment:
  name: fig5_peg_insertion_side
  figure: Fig. 5
  title: Comparative experiments on PegInsertionSide-v1
  methods: [cgthwm, tdmpc2, demo3, modem, tdmpc, sac, ppo]
  ablations: [none]
  seeds: 5
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
