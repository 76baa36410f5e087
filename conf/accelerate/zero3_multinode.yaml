# accelerate launch config: several nodes x 8 GPUs, DeepSpeed ZeRO-3. DVC runs on node 0 only;
# every other node runs `python stages/finetune.py --worker` (README, "Fine-tuning on a GPU
# cluster"). The stage fills in machine_rank, main_process_ip and main_process_port from the
# scheduler's environment (SLURM_NODEID / MASTER_ADDR / MASTER_PORT, or GALA_MACHINE_RANK /
# GALA_MAIN_IP); set num_machines and num_processes (= all GPUs of all nodes) for your
# allocation. Accumulation is not set here: the Accelerator owns it.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 3
  zero3_init_flag: true
  zero3_save_16bit_model: true
  offload_optimizer_device: none
  offload_param_device: none
  gradient_clipping: 1.0
  deepspeed_multinode_launcher: standard
mixed_precision: bf16
num_machines: 2
machine_rank: 0
num_processes: 16
main_process_port: 29500
rdzv_backend: c10d
same_network: true
main_training_function: main
use_cpu: false
