# The contact-geometry curriculum (paper Sec. IV-C; platform/curriculum.py). Bucket b pairs the
# ComplexPeg-Hole tier b (easy, medium, hard) with perturbation interval b; on PegInsertionSide-v1
# only the perturbation axis exists. Stages advance on training-episode success.
enabled: null              # null: on for cgthwm on ComplexPegHole-v1 / PegInsertionSide-v1, off otherwise
stage_weights:             # bucket sampling weights in stages 1, 2, 3 (each stage mostly its own bucket)
  - [1.0, 0.0, 0.0]
  - [0.3, 0.7, 0.0]
  - [0.2, 0.3, 0.5]
perturbation_intervals:    # |offset| of peg and box x, y, heading as fractions of PegInsertionSide-v1's ranges
  - [0.0, 0.333]           # (non-overlapping and increasing; [0, 1] is the original's randomization)
  - [0.333, 0.667]
  - [0.667, 1.0]
configurations_per_bucket: 2000  # fixed (object, poses) seeds per bucket, drawn once per run
recurring_share: 0.2       # of the episodes not replayed from the pool: this share draws one of the fixed seeds,
                           # so that a configuration recurs and the pool can measure it over tries; the rest
                           # draw fresh configurations, as diverse as the episodes of a run without the curriculum
episodes_per_evaluation: 10  # training episodes of a stage per success-rate evaluation
window: 5                  # K: evaluations in the sliding window
m_of_k: 4                  # M: of the K, at least M at or above the threshold
thresholds: [0.7, 0.7]     # eta_s: window-mean success to leave stage 1, stage 2
dwell_steps: 100000        # env steps in a stage before it may be left
smoothing_steps: 50000     # T of eq. 7: bucket weights interpolate over this many steps after a promotion
replay_mix:                # eq. 6 (alpha_current, alpha_prev, alpha_early) in stages 1, 2, 3
  - [1.0, 0.0, 0.0]
  - [0.8, 0.2, 0.0]
  - [0.7, 0.2, 0.1]
pool:                      # hard-case replay pool
  threshold: 0.3           # hard: success over its last `attempts` tries below this (it leaves at or above)
  attempts: 3              # tries before a failing configuration can count as hard
  probability: 0.1         # chance that an episode replays a hard configuration
  capacity: 1000           # configurations tracked at most (the oldest are forgotten)
