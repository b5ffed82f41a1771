# Top-level run settings; env/ and algo/ groups hold the rest.
defaults:
  - _self_
  - env: cartpole
  - algo: dqn
  - protocol: paper   # paper: the thesis's prose and equations; thesis_code: its published PyTorch code, as run
  # thesis_code's settings per algo and env (protocol_algo/, protocol_env/); paper has none
  - optional protocol_algo@algo: ${protocol}_${algo}
  - optional protocol_env@env: ${protocol}_${env}
  - logger: csv  # csv, tensorboard or wandb (experiments/conf/logger/)
  - override hydra/job_logging: stdout  # no run.log: a refused run must leave its directory empty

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

hydra:
  run:
    dir: outputs/${possjax.run_folder:${env},${algo.name}}/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S-%f}
    subdir: ${hydra.job.num}-${possjax.run_folder:${env},${algo.name}}
  callbacks:
    output_dir_check:
      _target_: possjax.experiments.run.OutputDirCheck
  output_subdir: null  # no .hydra/: config.yaml (written once the run owns its directory) is the record
  help:  # --help: the choices a user picks (the env group's factory/gymnax/brax files and protocol_* are internal)
    app_name: possjax-run
    template: |-
      possjax-run (in a checkout: python -m experiments.run): train one algorithm on one env, num_seeds seeds in
      one compiled program, into outputs/<env>-<algo>/<time>/.

        possjax-run env=hopper algo=onestep [key=value ...]

      == Choices ==
      algo=NAME       atomic, ddpg, dqn, ensemble, mv_ensemble, onestep, pdqn, zerostep
      env=NAME        cartpole, stochastic_cartpole, sparse_cartpole, lunar_lander, sparse_lunar_lander, hopper,
                      sparse_hopper, walker2d, sparse_walker2d, half_cheetah, sparse_half_cheetah, two_state,
                      deep_sea, deep_sea_stochastic (env.size=N)
      env=gymnax/<id>              any gymnax env, e.g. env=gymnax/Acrobot-v1
      env=brax/<name>              any brax env, e.g. env=brax/inverted_pendulum
      env=package.module:function  your own env: the function returns a possjax.envs.Environment
      protocol=NAME   paper (the thesis's prose), thesis_code (its published code, as it ran)
      logger=NAME     csv, tensorboard, wandb

      resume=RUN_DIR               continue a run from its latest checkpoint
      sweep.algo.KEY=[v1,v2,...]   train several values as one compiled program
      --multirun KEY=a,b           one job per value (hydra/launcher=joblib|submitit_local|submitit_slurm)

      == Config (defaults; override any key with key=value) ==
      $CONFIG
      Every key: docs/guides/cli.md. Hydra's own options: --hydra-help
  job:
    chdir: false
