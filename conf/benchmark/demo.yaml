# @package _global_
# Generated households (no download): written by the demo-data stage (params demo_data).
benchmarks:
  demo:
    # relative to the repo root; the demo-data stage's output
    root: data/households
    prepare:
      # the generator writes activities.txt (split by activity template); the fallback split
      # only applies to activities missing there
      seed: 0
      fallback_split: {train: 0.7, val: 0.15, test: 0.15}
      max_per_split: 0          # 0: every instance; N: the first N of each split (tests)
    # DBSCAN eps in the layout's units (gala_core/scene/layout.py)
    cluster_eps: 1.0
    # the shared BDDL simulator (evaluate.simulator) executes the plans
    executor: {}
    # the retrieval baseline's query: the whole task text (goal: a benchmark with a separate
    # goal sentence, ALFRED)
    retrieval_query: task
    # its own values of the shared tricl / finetune settings (config.BENCHMARK_OVERRIDES):
    # TriCL on the generated households: 100 epochs moved no node and merged 1 area (30 used)
    tricl: {epochs: 30}
    finetune: {}
# the demo-data stage generates it (demo-data@demo exists only when demo is enabled)
generated:
  demo: {}
