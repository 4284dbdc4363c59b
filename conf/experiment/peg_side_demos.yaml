# @package _global_
# The demonstration methods on ManiSkill's PegInsertionSide-v1 at CPU scale: MoDem and DEMO³ from 10
# scripted demos against TD-MPC2 without demos, 10k steps each (budget=cpu_hour, ~100 episodes of
# 100 steps; about an hour a job on a 2-core CPU). The paper's and MoDem's claim is sample efficiency
# early on: read success at each evaluation, not only the last. Record the demos first:
#   python -m platform.demos record env=peg_insertion_side count=10
# Launch: python -m platform.run -m +experiment=peg_side_demos hydra/launcher=parallel
# MoDem here is the paper's, on TD-MPC; for the one that differs from TD-MPC2 in its demos alone:
#   python -m platform.run -m +experiment=peg_side_demos method=modem method.backbone=tdmpc2
defaults:
  - override /env: peg_insertion_side
  - override /budget: cpu_hour

experiment:
  name: peg_side_demos
  figure: Demonstrations
  title: MoDem and DEMO³ against TD-MPC2 on PegInsertionSide-v1, at CPU scale
  methods: [tdmpc2, modem, demo3]
  ablations: [none]
  seeds: 3
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
