# One job of `experiments.reproduce FIGURE ... hydra/launcher=...` (experiments/reproduce_job.py): one run of the
# figures, with all its seeds, into <out>/runs/<env>/<variant>/attempt_<n>/ as reproduce itself would. reproduce
# writes the jobs file and sets every key below; the launcher's keys come from the command line.
defaults:
  - _self_
  - override hydra/job_logging: stdout

jobs: ???      # the jobs.json reproduce wrote: one {out, env, label, overrides, extra, episodes, seeds} per run
job: ???       # which of them this job runs (reproduce sweeps job=range(N))
num_seeds: 3   # seeds per run (reproduce passes its seeds=): one CPU device per seed
compile_cache: ~/.cache/possjax/xla  # XLA's persistent compilation cache, shared by the jobs (null: off)

hydra:
  sweep:
    dir: ???   # reproduce sets it: <out>/launches/<time>/ (the launcher's own files, e.g. .submitit/)
    subdir: .  # the runs go to <out>/runs/, not here
  output_subdir: null
  job:
    chdir: false
