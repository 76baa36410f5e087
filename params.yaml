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
  num_threads: 2
  tiny:
    d_model: 128
    heads: 4
    encoder_layers: 2
    decoder_layers: 2
    dropout: 0.1
    max_task_tokens: 128
    max_mentions: 128
    max_target_tokens: 512
    text_encoder: minilm
planner:
  max_new_tokens: 512
  batch_size: 32
  num_candidates: 8
  temperature: 1.0
  seed: 0
