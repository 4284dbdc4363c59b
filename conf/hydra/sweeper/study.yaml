# An Optuna study over the launcher (platform/sweep.py): `-m hydra/sweeper=study method=sac`.
# The shared tuning budget is here, the same for every method: n_trials trials of the command's
# budget (budget=...), each evaluated on validation episodes that no final evaluation uses.
defaults:
  - pruner: median         # median | threshold | nop (conf/hydra/sweeper/pruner/)
_target_: platform.sweep.StudySweeper
space: ${method.name}          # sweeps/<space>.yaml: the search space
study_name: ${method.name}-${env.name}-${budget.name}
storage: sqlite:///sweeps/studies.db   # any Optuna RDB URL (e.g. postgresql://...) for workers on a cluster
n_trials: 20                   # finished (complete or pruned) trials per study; the same command continues one
direction: maximize            # of trial.objective (eval/success_once by default)
validation_seed: 2000000       # validation episode i resets with seed 2,000,000 + i; final runs use env.eval_seed
sampler:
  _target_: optuna.samplers.TPESampler
  seed: 0
max_batch_size: null           # trials at once: set from the launcher by conf/config.yaml (null: one)
