# Hydra root config. params.yaml is this composition (regenerate: `python -m gala_core.params`);
# `dvc exp run -S detect=ultralytics` composes it for one experiment. Default data: generated
# households (dataset: demo), so a fresh clone runs end to end; `-S dataset=actplan1k` for the benchmark.
defaults:
  - dataset: demo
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
  - _self_
