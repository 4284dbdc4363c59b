# Stops a trial whose evaluation falls below `lower` (or above `upper`).
_target_: optuna.pruners.ThresholdPruner
lower: null
upper: null
n_warmup_steps: 0
