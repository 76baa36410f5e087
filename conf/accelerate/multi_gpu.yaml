# accelerate launch config: one node x N GPUs, plain DDP (fits models that fit one GPU: LoRA on
# InternVL3-8B, or the smaller InternVL3 sizes). Set num_processes to the GPUs of the node.
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
mixed_precision: bf16
num_machines: 1
machine_rank: 0
num_processes: 8
gpu_ids: all
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
