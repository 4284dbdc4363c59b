# No pruning: every trial runs its whole budget.
_target_: optuna.pruners.NopPruner
