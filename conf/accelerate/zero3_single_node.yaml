# accelerate launch config: one node x 8 GPUs, DeepSpeed ZeRO-3 (full fine-tuning of
# InternVL3-8B: parameters, gradients and Adam states sharded over the GPUs; the paper's 8 x H200).
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 3
  zero3_init_flag: true
  zero3_save_16bit_model: true
  offload_optimizer_device: none
  offload_param_device: none
  gradient_accumulation_steps: auto
  gradient_clipping: 1.0
mixed_precision: bf16
num_machines: 1
machine_rank: 0
num_processes: 8
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
