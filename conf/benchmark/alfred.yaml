# @package _global_
# ALFRED json_2.1.0 (this trimmed copy or the full release).
benchmarks:
  alfred:
    # relative to the repo root, or absolute
    root: ../shared/alfred
    prepare:
      seed: 0
      # the paper's L = {l_goal, l_1, ..., l_m}: append the annotation's step instructions
      step_instructions: true
      # which turk annotation of a trial gives the task text (0 = the first; falls back to 0)
      annotation: 0
      max_per_split: 0          # 0: every instance; N: the first N of each split (tests)
    # DBSCAN eps in metres (AI2-THOR x, y, z). 0.5 chosen on train (one trial per scene): the
    # largest hyperedge holds 33 % of a scene's objects, 18 % are noise; 0.75 chains whole
    # counter runs.
    cluster_eps: 0.5
    # the ALFRED executor (gala_core/benchmarks/alfred/executor.py); corr is the task type's goal
    executor:
      reach: anywhere        # objects pickable from anywhere | nearby (within reach_radius)
      reach_radius: 1.5      # metres: AI2-THOR's interaction distance
      implicit_open: true    # high-level actions open / close receptacles (ALFRED); false: ALFWorld
      check_affordances: true
    # its own values of the shared tricl / finetune settings (config.BENCHMARK_OVERRIDES)
    tricl: {}
    finetune: {}
