# Hydra root config. params.yaml is this composition (regenerate: `python -m gala_core.params`);
# `dvc exp run -S detect=ultralytics` composes it for one experiment.
# benchmark: the benchmarks the DAG runs, each a `foreach` item of every per-benchmark stage
# (conf/benchmark/<name>.yaml). Default: the generated households, so a fresh clone runs end to
# end with nothing beside it; the paper's two: `dvc exp run -S 'benchmark=[actplan1k,alfred]'`.
defaults:
  - _self_
  - benchmark: [demo]
  - detect: scene_graph
  - cluster: dbscan
  - area_label: embedding
  - counterfactual: embedding
  - evaluate: default
  - demo_data: default
  - render: default
  - tricl: default
  - sft: default
  - finetune: tiny
  - planner: default
# benchmarks with human plan-correctness labels (fit-judge); conf/benchmark/actplan1k.yaml adds itself
human_labels: {}
# benchmarks the pipeline generates (demo-data); conf/benchmark/demo.yaml adds itself
generated: {}
