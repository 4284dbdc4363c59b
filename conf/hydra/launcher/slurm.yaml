# Jobs as a SLURM job array (submitit). Usually only the partition changes:
#   python -m platform.run -m hydra/launcher=slurm hydra.launcher.partition=gpu seed=0-4
# A job that SLURM preempts or that reaches its time limit gets SIGUSR2 (signal_delay_s before the
# end), writes a checkpoint and requeues itself; the requeued job continues the same MLflow run.
defaults:
  - submitit_slurm
partition: null            # e.g. gpu
account: null
qos: null
timeout_min: 1440          # wall-clock limit per job (a longer run requeues itself at the limit)
max_num_timeout: 20        # how many times a job may requeue itself at its time limit
signal_delay_s: 120        # SIGUSR2 this long before the limit: time to write a checkpoint
cpus_per_task: 4
gpus_per_node: 1           # device=auto then trains on it; 0 or null for CPU-only jobs
tasks_per_node: 1
mem_gb: 32
array_parallelism: ${if_null:${launch.max_parallel},256}   # jobs of the array running at once
setup:                     # run in the batch script before the job: the repo's venv
  - source ${repo_root:}/.venv/bin/activate
