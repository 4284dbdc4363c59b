# One job = one tracked run. Every value a run depends on is in this tree.
defaults:
  - method: cgthwm         # the paper's method; baselines: sac, ppo, tdmpc2, tdmpc, modem, demo3
  - env: peg_insertion_side
  - curriculum: contact_geometry
  - ablation: none
  - budget: smoke
  - tracking: embedded
  - override hydra/launcher: local   # where jobs run: local | parallel | slurm
  - override hydra/sweeper: jobs     # a sweep's jobs, less those already finished (platform/job_sweeper.py) | study
  - _self_

seed: 0
device: auto               # torch device for the agent: auto (cuda when the job has a GPU) | cpu | cuda
torch_threads: null        # null: the cores a job has (cores // launch.max_parallel with hydra/launcher=parallel); logged as used
fused_kernels: auto        # the CPU C kernels (agents/common/fused.py): auto = where they build | on = fail without them | off = torch only
resume: auto               # auto: skip jobs whose run finished, continue unfinished ones in the same run; never
demos:                     # demonstrations, for the methods that learn from them (modem, demo3)
  path: demos/${env.name}.h5   # from `python -m platform.demos record env=NAME count=N` (ManiSkill's trajectory format)
  count: 10                # episodes used (the paper: 10 for DEMO³ and MoDem)
checkpoint:                # every method: networks, optimizers, replay buffer, RNG states, the loop's step
  every: ${budget.eval_every}   # env steps between checkpoints (also on SIGTERM/SIGUSR2 and at the end); 0: only those
  path: ${hydra:runtime.output_dir}/checkpoint.pt
  resume: null             # another run's checkpoint.pt to start a NEW run from (e.g. with a longer budget)
trial:                     # set by hydra/sweeper=study for each of its trials (platform/sweep.py); null otherwise
  study: null              # the Optuna study's name
  storage: null            # its storage URL
  number: null             # the trial's number in the study
  objective: eval/success_once   # the evaluation metric reported after each evaluation, and returned
  parent_run: null         # the study's MLflow run, this trial's run is its child
launch:
  max_parallel: null       # jobs at once: hydra/launcher=parallel: null = cores // torch_threads; slurm: array limit
  max_jobs: 500            # a sweep of more jobs stops in the preflight (a typo guard); raise it to launch more

hydra:
  job:
    chdir: false           # jobs run from the repo root; paths in conf/ stay relative to it
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${method.name}_s${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${method.name}_s${seed}
  sweeper:                 # the parallel launcher runs max_parallel jobs at a time; the others take all at once
    max_batch_size: ${sweep_batch:${hydra:runtime.choices.hydra/launcher},${launch.max_parallel},${torch_threads}}
