# Stops a trial whose evaluation is below the median of the finished trials' at the same step.
_target_: optuna.pruners.MedianPruner
n_startup_trials: 5        # no pruning until this many trials finished
n_warmup_steps: 0          # env steps before a trial may be pruned
