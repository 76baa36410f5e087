# GPU recipe (paper): InternVL3-8B, full fine-tuning, 30 epochs, Adam lr 2e-5, no weight decay,
# global batch 128 (by accumulation), frames 448x448, bf16, gradient checkpointing.
backend: internvl
# e.g. conf/accelerate/multi_gpu.yaml (1 node x N GPUs) or conf/accelerate/zero3_multinode.yaml
launcher: conf/accelerate/zero3_single_node.yaml
seed: 0
epochs: 30
lr: 2.0e-05
weight_decay: 0.0
warmup_ratio: 0.03
global_batch_size: 128
per_device_batch_size: 1
max_grad_norm: 1.0
mixed_precision: bf16
save_every_steps: 200
keep_checkpoints: 2
max_steps: 0
resume: auto
num_threads: 8
internvl:
  # Local folder of OpenGVLab/InternVL3-8B-hf (nothing is downloaded at run time).
  model_path: models/InternVL3-8B-hf
  # full | lora (peft)
  method: full
  lora_r: 16
  lora_alpha: 32
  lora_dropout: 0.05
  lora_target_modules: [q_proj, k_proj, v_proj, o_proj, gate_proj, up_proj, down_proj]
  freeze_vision: false
  gradient_checkpointing: true
  image_size: 448
  max_length: 8192
  attn_implementation: sdpa
