# The run keys and the default env, algo and logger of possjax.compose_config; the groups env/, algo/
# and logger/ hold the rest. An application's config.yaml may add groups (possjax/conf/__init__.py).
defaults:
  - _self_
  - env: cartpole
  - algo: dqn
  - logger: csv  # csv, tensorboard or wandb (possjax/conf/logger/)

seed: 0               # base seed, in [0, 2**64): seed i of the run uses the i-th split of its key (PRNGKey(seed) below 2**32)
num_seeds: 3          # independent seeds trained together in one compiled program
total_steps: 150000   # env steps per seed
total_episodes: null  # per seed, the thesis's budget unit: run until every seed has finished this many (total_steps is then unused); each seed keeps its first N
log_every: 5000       # env steps per compiled chunk: progress, metrics and NaN checks happen between chunks
eval_every: 25000     # env steps between greedy evaluations (0: never)
eval_episodes: 5      # greedy episodes per seed at each evaluation
eval_video: false     # true: at each evaluation, seed 0's first greedy episode as a GIF in videos/ (and to the logger)
checkpoint_every: 50000  # env steps between checkpoints (0: only at the end)
keep_checkpoints: 2   # how many of the latest checkpoints stay on disk
resume: null          # path of an earlier run directory to continue
compile_cache: ~/.cache/possjax/xla  # CLI only: XLA's persistent compilation cache, so a rerun or resume skips the compile (null: off)
sweep: {}             # sweep.algo.KEY=[v1,v2,...]: train these values of numeric hyperparameters (several keys: their grid) as ONE compiled program, one run directory per variant
