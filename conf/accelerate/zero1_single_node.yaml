# accelerate launch config: one node x 8 GPUs, DeepSpeed ZeRO-1 (the default for InternVL3-8B:
# InternVL's own 8B fine-tune recipe; docs/gpu.md has the memory and traffic estimate). The
# bf16 weights and gradients are replicated, the fp32 master weights and Adam states are
# sharded over the GPUs, and gradients are reduced once per optimiser step.
# Accumulation is not set here: the Accelerator owns it (gala_core/planning/train.py derives
# global_batch_size / (per_device_batch_size x GPUs)) and DeepSpeed's value is filled from it.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 1
  zero3_init_flag: false
  offload_optimizer_device: none
  offload_param_device: none
  gradient_clipping: 1.0
mixed_precision: bf16
num_machines: 1
machine_rank: 0
num_processes: 8
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
