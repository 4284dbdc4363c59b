# @package _global_
# The demonstration methods at CPU scale (docs/methods.md "Demonstrations on ManiSkill, measured"): MoDem and DEMO³ from 10
# scripted PushCube-v1 demos against TD-MPC2 without demos, 10k steps each (budget=cpu_hour,
# about an hour a job on a 2-core CPU). MoDem and TD-MPC2 train on the dense reward, DEMO³ on
# its stage reward (info["stage"]: behind the cube, in the goal). Record the demos first:
#   python -m platform.demos record env=push_cube count=10
# Launch: python -m platform.run -m +experiment=push_cube_demos hydra/launcher=parallel
defaults:
  - override /env: push_cube
  - override /budget: cpu_hour

experiment:
  name: push_cube_demos
  figure: Demonstrations
  title: MoDem and DEMO³ against TD-MPC2 on PushCube-v1, at CPU scale
  methods: [tdmpc2, modem, demo3]
  ablations: [none]
  seeds: 3
tracking:
  experiment: ${experiment.name}
hydra:
  sweeper:
    params: ${experiment_matrix:${experiment}}
