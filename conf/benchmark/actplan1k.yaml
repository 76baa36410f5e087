# @package _global_
# ActPlan-1K (HKUST-KnowComp/ActPlan-1K, MIT), either public layout.
benchmarks:
  actplan1k:
    # relative to the repo root, or absolute
    root: ../shared/actplan1k
    prepare:
      # seed of the activity-level fallback split for activities missing from activities.txt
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
    # its own values of the shared tricl / finetune settings (config.BENCHMARK_OVERRIDES),
    # chosen on train alone by measure/bench_tricl_probe.py (results/tricl_probe.json): TriCL
    # without feature masks (an earlier round, at alpha 0.5), and at the paper's alpha 1 all
    # three temperatures 0.5 (activity-grouped out-of-fold room probe 0.848 over seeds 0-2
    # against 0.826 at 0.07). TriCL trains on train's graphs only (the shared
    # tricl.train_splits): val and test, the splits the tables report, stay unseen (inductive;
    # tests/test_inductive.py fails on a benchmark that trains on them)
    tricl:
      views: {node_feature_mask: 0.0, hyperedge_feature_mask: 0.0}
      tau_n: 0.5
      tau_g: 0.5
      tau_m: 0.5
    finetune: {}
# ActPlan-1K ships human correctness labels: fit-judge@actplan1k fits the Corr judge on them
human_labels:
  actplan1k: {}
