# accelerate launch config: 2 CPU processes (gloo), for checking the distributed path locally.
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_CPU
mixed_precision: "no"
num_machines: 1
machine_rank: 0
num_processes: 2
use_cpu: true
main_training_function: main
