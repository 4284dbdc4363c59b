# @package _global_
# Fig. 4 of the paper: the seven methods on ComplexPegHole-v1 over its full target distribution
# (every evaluation also per tier), 5 seeds, 5M interaction steps (budget=paper).
# Launch: python -m platform.run -m +experiment=fig4_complex_peg_hole [budget=smoke] [seed=0-1]
defaults:
  - override /env: complex_peg_hole
  - override /budget: paper

experiment:
  name: fig4_complex_peg_hole
  figure: Fig. 4
  title: Comparative experiments on ComplexPeg-Hole
  methods: [cgthwm, tdmpc2, demo3, modem, tdmpc, sac, ppo]  # the paper's rows (Table I's order)
  ablations: [none]
  seeds: 5                 # seeds 0..seeds-1
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
