# accelerate launch config: one node x 8 GPUs, DeepSpeed ZeRO-3 (the option for models whose
# bf16 weights do not fit one GPU beside their gradients, e.g. InternVL3-38B; for InternVL3-8B
# zero1_single_node.yaml is faster: ZeRO-3 gathers the weights three times per micro-step).
# Accumulation is not set here: the Accelerator owns it and DeepSpeed is filled from it.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 3
  zero3_init_flag: true
  zero3_save_16bit_model: true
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
