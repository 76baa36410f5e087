# Hydra root config. params.yaml is this composition (regenerate: `python -m gala_core.params`);
# `dvc exp run -S detect=ultralytics` composes it for one experiment.
defaults:
  - dataset: actplan1k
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
