# hydra/launcher=joblib: a --multirun's jobs as parallel processes on this machine (pip install "possjax[launchers]").
# One job is one run with all its seeds, written where the basic launcher writes it (hydra.sweep.dir/subdir);
# every job uses the same XLA compilation cache (compile_cache), so runs of one program compile it once.
# possjax/experiments/launchers.py merges these keys into the plugin's own config of the same name.
n_jobs: ${possjax.runs_per_host:${num_seeds}}  # runs at a time: one CPU core per seed (the host's cores // num_seeds, at least 1)
prefer: processes  # each run its own process: JAX sizes its CPU devices per process (possjax.devices)
