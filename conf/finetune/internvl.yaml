# GPU recipe (paper): InternVL3-8B, full fine-tuning, 30 epochs, Adam lr 2e-5, no weight decay,
# global batch 128 (by accumulation), frames 448x448, bf16, gradient checkpointing. Layout as in
# InternVL's own 8B fine-tune: ViT frozen, DeepSpeed ZeRO-1, 4 sequences per GPU (8 x H200:
# accumulation 128 / (4 x 8) = 4); docs/gpu.md gives the memory estimate behind it.
backend: internvl
# conf/accelerate/zero1_single_node.yaml (default), zero3_single_node.yaml (larger models),
# zero3_multinode.yaml (several nodes, see docs/gpu.md) or multi_gpu.yaml (DDP, LoRA)
launcher: conf/accelerate/zero1_single_node.yaml
seed: 0
epochs: 30
lr: 2.0e-05
weight_decay: 0.0
warmup_ratio: 0.03
global_batch_size: 128
per_device_batch_size: 4
max_grad_norm: 1.0
mixed_precision: bf16
# ActPlan-1K's 240 train records make 2 optimiser steps per epoch (60 in 30 epochs): a resumable
# checkpoint every 10 steps (5 epochs); each is ~110 GB for the 8B model (weights + Adam states).
save_every_steps: 10
keep_checkpoints: 2
max_steps: 0
resume: auto
num_threads: 8
internvl:
  # Local folder of OpenGVLab/InternVL3-8B-hf (nothing is downloaded at run time).
  model_path: models/InternVL3-8B-hf
  # full | lora (peft)
  method: full
  # LoRA's own learning rate (InternVL's LoRA fine-tune uses 4e-5); `lr` above is full fine-tuning's
  lora_lr: 4.0e-05
  lora_r: 16
  lora_alpha: 32
  lora_dropout: 0.05
  lora_target_modules: [q_proj, k_proj, v_proj, o_proj, gate_proj, up_proj, down_proj]
  # InternVL's reference fine-tune freezes the ViT (InternViT-300M): the MLP projector and the
  # language model train
  freeze_vision: true
  gradient_checkpointing: true
  image_size: 448
  max_length: 8192
  attn_implementation: sdpa
