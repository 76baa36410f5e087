# accelerate launch config: 2 processes on a machine without GPUs, for checking the distributed
# path locally. accelerate 1.x starts several --cpu processes only through mpirun; MULTI_GPU
# starts them through torchrun, and gala_core.planning.train.make_accelerator then runs them on
# the CPU over gloo (no GPU, or ACCELERATE_USE_CPU=true).
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
mixed_precision: "no"
num_machines: 1
machine_rank: 0
num_processes: 2
main_process_port: 29533
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
