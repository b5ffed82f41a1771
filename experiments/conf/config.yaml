# The command line's config: possjax's run defaults (possjax/conf/run.yaml, found on the search path) with
# the thesis's presets (protocol/) and Hydra's settings of the CLI.
defaults:
  - run
  - protocol: paper   # paper: the thesis's prose and equations; thesis_code: its published PyTorch code, as run
  # thesis_code's settings per algo and env (protocol_algo/, protocol_env/); paper has none
  - optional protocol_algo@algo: ${protocol}_${algo}
  - optional protocol_env@env: ${protocol}_${env}
  - override hydra/job_logging: stdout  # no run.log: a refused run must leave its directory empty
  - _self_

hydra:
  searchpath:
    - pkg://possjax.conf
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
