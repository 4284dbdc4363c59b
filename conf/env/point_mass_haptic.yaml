# PointMassHaptic-v0 (platform/tasks/point_mass.py): the goal is hidden from `state` and felt only
# through the haptics window (a spring force towards it): a toy whose outcome depends on haptics.
defaults:
  - point_mass
  - _self_

name: point_mass_haptic
id: PointMassHaptic-v0
haptics:
  enabled: true            # false (ablation=haptic_removed) removes the `haptics` key
  zeroed: false            # true (ablation=haptic): the window is there, all zeros
  window: 4                # frames in the window (one per step here)
