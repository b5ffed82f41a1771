# hydra/launcher=submitit_local: a --multirun's jobs as submitit jobs on this machine, all started at once: a local
# rehearsal of submitit_slurm, with the same job folders (pip install "possjax[launchers]").
# One job is one run with all its seeds, written where the basic launcher writes it (hydra.sweep.dir/subdir); its
# stdout/stderr in hydra.sweep.dir/.submitit/<job id>/. The local executor hides the GPUs unless gpus_per_node is
# set (then every job sees the first gpus_per_node of them).
# possjax/experiments/launchers.py merges these keys into the plugin's own config of the same name.
timeout_min: 4320    # a job still running after this is stopped (3 days)
nodes: 1             # one job = one run = one process: the run's seeds are one compiled program
tasks_per_node: 1
cpus_per_task: ${num_seeds}  # one CPU core per seed
