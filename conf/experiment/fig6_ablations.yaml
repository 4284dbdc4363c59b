# @package _global_
# Fig. 6 of the paper: CG-THWM on ComplexPegHole-v1 without haptics, without the curriculum and
# with a single haptic frame, against the full method; 5 seeds, 5M steps.
defaults:
  - override /env: complex_peg_hole
  - override /budget: paper

experiment:
  name: fig6_ablations
  figure: Fig. 6
  title: Ablations of CG-THWM on ComplexPeg-Hole
  methods: [cgthwm]
  ablations: [none, haptic, curriculum, window_1]
  seeds: 5
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
