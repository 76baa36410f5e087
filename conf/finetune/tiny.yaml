# CPU default: the tiny pointer-decoder planner (gala_core/planning/tiny.py), nothing downloaded.
backend: tiny
# Launcher: null runs in this process; a conf/accelerate/*.yaml runs `accelerate launch` with it.
launcher: null
seed: 0
# epochs, lr and batch sizes: a benchmark may set its own (benchmarks.<name>.finetune; ALFRED does)
epochs: 20
lr: 0.001
weight_decay: 0.01
warmup_ratio: 0.05
global_batch_size: 16
per_device_batch_size: 16
max_grad_norm: 1.0
mixed_precision: "no"
save_every_steps: 200
keep_checkpoints: 2
max_steps: 0
resume: auto
# torch threads training, the task token states and predict's decoding run on; the text model
# keeps 1 for its sentence embeddings (gala_core/embeddings.py). 1: on ALFRED's train records
# at load ~3 on the 2-core machines, 1 thread took 0.85 s a step and 2 threads 2.33 s (OpenMP
# threads spin-waiting for a core another process holds); until this setting was honoured,
# every run trained on 1 anyway
num_threads: 1
# length bucketing of the tiny planner's batches: target (sort by plan length) | encoder (by
# task tokens + mentions, then plan length: less padding in the encoder, where most FLOPs are)
# | grid (slabs of similar encoder length, each cut by plan length: close in both)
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
  # the TriCL block (16 + 16 PCA components and D's 3 per mention) before it joins the text
  # features: none | standardise (per column, statistics of train's mentions) | layernorm (its
  # own LayerNorm). Chosen on ActPlan-1K train out of fold (measure/planner_choice.py
  # --choice tricl_norm, highest Exec over seeds 0 1 2, results/tricl_block_norm.json): none
  # 79.28, standardise 79.20, layernorm 79.14, every difference well inside its interval
  tricl_norm: none
# Joint training (Table 2's "GaLa (joint)" row; gala_core/planning/joint.py): the TriCL block's
# columns come from a live TriCL encoder, initialised from tricl-encode's encoder.pt, trained
# with L = L_plan + tricl_weight * L_TriCL (the planner's gradient reaches the encoder); the
# encoder is saved beside the planner (model/joint.safetensors) and predict encodes with it.
# Needs sft.knowledge refined. Off: the planner reads tricl-encode's features as written.
# Off by default, decided on ActPlan-1K train out of fold (measure/planner_choice.py
# --choice joint, seeds 0 1 2, results/joint_default.json): joint Exec -0.50 [-3.57, +2.24]
# against separate, LCS +0.003 [-0.006, +0.011]; the rule asked for a gain above 0.
joint:
  enabled: false
  tricl_weight: 0.5         # the paper's weight of the TriCL loss beside the SFT objective
