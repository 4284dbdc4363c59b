# @package _global_
# Fig. 7 of the paper: CG-THWM on ComplexPegHole-v1 with haptic windows of 1, 2, 4, 6 (the
# default, ablation=none) and 10 frames; 5 seeds, 5M steps.
defaults:
  - override /env: complex_peg_hole
  - override /budget: paper

experiment:
  name: fig7_windows
  figure: Fig. 7
  title: Haptic window length of CG-THWM on ComplexPeg-Hole
  methods: [cgthwm]
  ablations: [window_1, window_2, window_4, window_6, window_10]
  seeds: 5
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
