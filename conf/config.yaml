# One job = one tracked run. Every value a run depends on is in this tree.
defaults:
  - method: cgthwm         # the paper's method; baselines: sac, ppo, tdmpc2, tdmpc
  - env: peg_insertion_side
  - curriculum: contact_geometry
  - ablation: none
  - budget: smoke
  - tracking: embedded
  - override hydra/launcher: local
  - _self_

seed: 0
device: cpu                # torch device for the agent: cpu | cuda
torch_threads: null        # null keeps torch's default; set 1 when many jobs share a machine
checkpoint:                # world-model agents: networks, optimizers, replay buffer, RNG states
  every: 0                 # env steps between checkpoints; 0: only at the end of training
  path: ${hydra:runtime.output_dir}/checkpoint.pt
  resume: null             # a checkpoint.pt to continue from (its step onwards, same method)

hydra:
  job:
    chdir: false           # jobs run from the repo root; paths in conf/ stay relative to it
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${method.name}_s${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${method.name}_s${seed}
