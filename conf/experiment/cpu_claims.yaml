# @package _global_
# The paper's claims at CPU scale (README "CPU tier"): on the insertion tier, CG-THWM against its
# own ablations (no haptics, no curriculum) and against TD-MPC2 and SAC, 3 seeds, 10k steps each
# (budget=cpu_tier). The claim metric is eval/hard/success (0.5-1 mm clearance); every tier is logged.
# Launch: python -m platform.run -m +experiment=cpu_claims hydra/launcher=parallel
defaults:
  - override /env: insertion
  - override /budget: cpu_tier

experiment:
  name: cpu_claims
  figure: CPU tier
  title: CG-THWM's claims on the CPU insertion tier
  methods: [cgthwm, tdmpc2, sac]
  ablations: [none, haptic, curriculum]
  ablations_of: {tdmpc2: [none], sac: [none]}   # the baselines as they are: the curriculum is CG-THWM's
  seeds: 3
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
