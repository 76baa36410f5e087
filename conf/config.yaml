# Hydra root config. params.yaml is this composition (regenerate: `python -m gala_core.params`);
# `dvc exp run -S detect=ultralytics` composes it for one experiment.
defaults:
  - dataset: actplan1k
  - detect: scene_graph
  - cluster: dbscan
  - evaluate: default
  - sft: default
  - finetune: tiny
  - planner: default
  - _self_
