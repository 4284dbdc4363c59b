# MoDem (Hansen et al., ICLR 2023), agents/modem.py, on TD-MPC2's world model: behaviour cloning,
# seeding with the clone, then demos oversampled in every batch on a falling schedule.
defaults:
  - tdmpc2                 # the world model's values, each commented there
  - _self_

name: modem
demo_path: ${demos.path}   # ManiSkill trajectory .h5 (+ .json) from `python -m platform.demos record`
demo_count: ${demos.count} # episodes used; the paper compared at 10 (MoDem's own papers used 5)
bc_iterations: null        # behaviour-cloning steps before interaction; null: 2 x demos x episode length (MoDem)
bc_lr: 3.0e-4              # Adam on encoder and policy prior during cloning
bc_validation_every: 0     # 0: clone on every demo; N: hold one out, keep the clone best on it every N steps
demo_fraction: [0.75, 0.25, 50000]  # share of each batch from the demos: from, to, linearly over env steps (Adroit)
handover_steps: 0          # after the seed phase the clone acts with probability (N - step) / N; 0: never
