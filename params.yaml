# Composed from conf/ by `python -m gala_core.params` (Hydra). Stages read this file;
# edit it directly for a one-off change, or edit conf/ and regenerate.
human_labels: {}
generated:
  demo: {}
benchmarks:
  demo:
    root: data/households
    prepare:
      seed: 0
      fallback_split:
        train: 0.7
        val: 0.15
        test: 0.15
      max_per_split: 0
    cluster_eps: 1.0
    executor: {}
    retrieval_query: task
    tricl:
      epochs: 30
    finetune: {}
detect:
  backend: scene_graph
  layout:
    room_gap: 10.0
    furniture_spacing: 3.0
    object_radius: 0.6
cluster:
  min_samples: 2
  noise: singleton
area_label:
  taxonomy:
    kitchen:
    - kitchen
    dining room:
    - dining_room
    living room:
    - living_room
    - television_room
    - lobby
    bathroom:
    - bathroom
    bedroom:
    - bedroom
    - childs_room
    - guest_room
    laundry room:
    - utility_room
    - laundry_room
    storage room:
    - storage_room
    - closet
    - pantry_room
    office:
    - home_office
    - office
    garage:
    - garage
    entrance:
    - entryway
    - entrance
    - porch
    corridor:
    - corridor
    - hallway
    playroom:
    - playroom
    - gym
  backend: embedding
  anchor_template: things found in a {area}
  temperature: 0.05
  fit_split: train
  neighbours: 1
  neighbour_temperature: 0.05
  zero_shot_weight: 0.2
  prior_weight: 0.0
  support_weight: 8.0
  informative_weight: 0.0
counterfactual:
  fit_split: train
  backend: embedding
  C: 0.1
  goal_markers:
  - the goal is
  - goal
  - ensure
  additive_cues:
  - also
  - additionally
  - another
  - extra
  - as well
  abnormal_anchors:
  - something broken, burnt, dirty, stained or spoiled
  - something frozen, wet, dusty or damaged
  normal_anchors:
  - something clean, ordinary and in its usual place
evaluate:
  plans:
  - gpt4v
  - gemini
  - gold
  - gold_2
  - gold_2_vs_1
  - gold_1_vs_2
  reference: gold_1
  lcs_threshold: 0.8
  grounding_threshold: 0.6
  agreement_fit_split: train
  simulator:
    hand_capacity: null
    proximity: spot
    require_open: true
    closed_default: openable
    strict_affordances: false
    undeclared_scene_objects: true
    implicit_grab: true
    clean_needs_tool: false
    slice_needs_tool: false
    max_steps: 20000
    max_step_chars: 500
    reading: strict
  judge: learned
  judge_model: null
  judge_faithful_pass: false
  judge_fit:
    split: train
    allow_non_train_split: false
    C_grid:
    - 0.03
    - 0.1
    - 0.3
    gold_weights:
    - 0.0
    - 0.25
    - 0.5
    - 1.0
    feature_sets:
    - reference
    - reference_semantic
    folds: 5
    min_gold_acceptance: 0.6
    max_rate_gap: 0.05
    negatives:
      kinds:
      - cut_short
      - no_placing
      - broken_order
      - swapped_objects
      - other_activity
      weights:
      - 0.0
      - 0.1
      - 0.25
      - 0.5
      seed: 0
      min_unfinished_rejection: 0.0
demo_data:
  n: 360
  seed: 0
  frames: true
render:
  max_samples: 24
  cf_threshold: 0.5
  dpi: 90
  figure_split: val
  figure_seed: 0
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
  node_skip: false
  text_residual: false
  hidden_dim: 256
  proj_dim: 256
  losses:
  - n
  - g
  - m
  tau_n: 0.07
  tau_g: 0.07
  tau_m: 0.07
  alpha_g: 1.0
  alpha_m: 1.0
  epochs: 100
  lr: 0.0005
  weight_decay: 0.0
  batch_size: 64
  seed: 0
  untrained: false
  num_threads: 1
  train_splits:
  - train
  planner_dim: 16
  planner_fit_rows: 16000
  knowledge:
    move_below:
    - 0.0
    - 0.5
    - 0.7
    - 0.9
    move_margin:
    - 0.1
    - 0.0
    merge_cosine:
    - 1.01
    - 0.99
    - 0.95
    - 0.9
    folds: 3
    scores: unmasked
  probe:
    C:
    - 0.01
    - 0.1
    - 1.0
    folds: 3
    max_iter: 300
    max_fit_nodes: 16000
sft:
  knowledge: refined
  target: gold_1
  cot: false
  cot_template: 'Areas: {areas}'
  max_context_tokens: 8192
  image_tokens: 256
  tokenizer: null
  prompt_template: '{images}{task}

    The scene as a hypergraph of areas, objects and their attributes (G_k):

    {knowledge}

    Write the plan, one action(object) step per line.'
  prompt_template_none: '{images}{task}

    Write the plan, one action(object) step per line.'
finetune:
  backend: tiny
  launcher: null
  seed: 0
  epochs: 20
  lr: 0.001
  weight_decay: 0.01
  warmup_ratio: 0.05
  global_batch_size: 16
  per_device_batch_size: 16
  max_grad_norm: 1.0
  mixed_precision: 'no'
  save_every_steps: 200
  keep_checkpoints: 2
  max_steps: 0
  resume: auto
  num_threads: 1
  bucket: target
  tiny:
    d_model: 128
    heads: 4
    encoder_layers: 2
    decoder_layers: 2
    dropout: 0.1
    ffn_mult: 4
    max_task_tokens: 128
    max_mentions: 128
    max_target_tokens: 512
    text_encoder: minilm
    tricl_norm: none
  joint:
    enabled: false
    tricl_weight: 0.5
planner:
  max_new_tokens: 160
  batch_size: 32
  num_candidates: 8
  temperature: 1.0
  seed: 0
  internvl:
    batch_size: 4
    max_sequences: 16
