# hydra/launcher=submitit_slurm: a --multirun's jobs as one Slurm job array (pip install "possjax[launchers]"); the
# command waits for the jobs and reports their results. One job is one run with all its seeds, written where the
# basic launcher writes it (hydra.sweep.dir/subdir, on the shared file system); its stdout/stderr and sbatch script
# in hydra.sweep.dir/.submitit/<job id>/. The keys marked EDIT are the cluster's; the others are possjax's defaults.
# possjax/experiments/launchers.py merges these keys into the plugin's own config of the same name.
partition: null      # EDIT: the Slurm partition (null: the cluster's default)
account: null        # EDIT: the account to charge, if the cluster wants one
qos: null            # EDIT: quality of service, if the cluster wants one
timeout_min: 1440    # EDIT: the job's time limit in minutes (at most the partition's); at it the job is checkpointed and requeued
gpus_per_node: null  # EDIT: 1 on a GPU partition (a run's seeds share one accelerator); null: CPU only
mem_gb: 16           # EDIT: memory per job (MJX envs with large buffers want more)
setup: null          # EDIT: shell lines run before the job, e.g. ["module load cuda/12", "source ~/venvs/possjax/bin/activate"]
nodes: 1             # one job = one run = one process: the run's seeds are one compiled program
tasks_per_node: 1
cpus_per_task: ${num_seeds}  # one CPU core per seed (on a CPU node each seed has its own XLA device)
array_parallelism: 256       # at most this many runs at once
name: possjax        # the Slurm job name
# Preemption and time limits: Slurm sends SIGUSR2 signal_delay_s before the limit (and at a preemption); the run
# finishes its chunk, writes a checkpoint and hands the signal to submitit, which requeues the job. The requeued job
# starts into the same run directory with the same config, and so continues from that checkpoint (possjax.train).
signal_delay_s: 120  # time for the chunk under way and its checkpoint (a chunk is log_every env steps: seconds)
max_num_timeout: 20  # requeues at the time limit before the job is given up (preemptions do not count)
