# Jobs run one after another in this process (Hydra's basic launcher).
defaults:
  - basic
