# ComplexPegHole-v1: PegInsertionSide-v1's robot and scene with ComplexPeg-Hole objects
# (platform/tasks/complex_peg_hole): tilted, rotated, polygonal and tight holes.
defaults:
  - peg_insertion_side     # everything else as on PegInsertionSide-v1
  - _self_

name: complex_peg_hole
id: ComplexPegHole-v1
task_kwargs:               # passed to the ManiSkill env
  dataset: null            # a parquet from `python -m platform.dataset build`; null: build the table in memory
  dataset_size: 100000     # objects in the in-memory table (deterministic for dataset_seed)
  dataset_seed: 0
  tier: null               # easy | medium | hard | null (all)
  object_ids: null         # explicit dataset rows, e.g. [3, 17]; overrides tier
