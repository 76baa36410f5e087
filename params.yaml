# Composed from conf/ by `python -m gala_core.params` (Hydra). Stages read this file;
# edit it directly for a one-off change, or edit conf/ and regenerate.
dataset:
  name: actplan1k
  root: ../shared/actplan1k
  seed: 0
  fallback_split:
    train: 0.7
    val: 0.15
    test: 0.15
detect:
  backend: scene_graph
  layout:
    room_gap: 10.0
    furniture_spacing: 3.0
    object_radius: 0.6
cluster:
  eps: 1.0
  min_samples: 2
  noise: singleton
evaluate:
  plans:
  - gpt4v
  - gemini
  - gold
  - gold_2
  reference: gold_1
  lcs_threshold: 0.8
  grounding_threshold: 0.6
  agreement_fit_split: train
  simulator:
    hand_capacity: null
    proximity: spot
    require_open: true
    closed_default: explicit
    strict_affordances: false
    undeclared_scene_objects: true
    implicit_grab: true
    clean_needs_tool: false
    slice_needs_tool: false
    max_steps: 20000
tricl:
  text_model: null
  texts:
    attribute: '{attribute}'
    counterfactual_attribute: '{attribute} (counterfactual)'
    separator: ', '
    counterfactual_threshold: 0.5
    hyperedge: '{area}'
    missing_area: ''
    readable_relations: true
  views:
    node_feature_mask: 0.2
    hyperedge_feature_mask: 0.2
    incidence_mask: 0.2
  layers: 2
  hidden_dim: 256
  proj_dim: 256
  losses:
  - n
  - g
  - m
  tau_n: 0.07
  tau_g: 0.07
  tau_m: 0.07
  alpha_g: 0.5
  alpha_m: 0.5
  epochs: 100
  lr: 0.0005
  weight_decay: 0.0
  batch_size: 64
  seed: 0
  num_threads: 1
  train_splits:
  - train
  knowledge:
    move_below: 0.5
    move_margin: 0.1
    merge_cosine: 0.95
  probe:
    C:
    - 0.01
    - 0.1
    - 1.0
    folds: 3
    max_iter: 300
