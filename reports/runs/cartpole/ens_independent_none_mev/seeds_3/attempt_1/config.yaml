seed: 0
num_seeds: 3
total_steps: 150000
total_episodes: 1000
log_every: 5000
eval_every: 0
eval_episodes: 5
eval_video: false
checkpoint_every: 50000
keep_checkpoints: 2
resume: null
compile_cache: ~/.cache/possjax/xla
sweep: {}
env:
  name: cartpole
  time_limit: null
algo:
  name: ensemble
  hidden: 128
  layers: 1
  activation: relu
  lr: 0.001
  batch_size: 256
  gamma: 0.99
  epsilon: 0.1
  tau: 0.05
  train_every: 5
  learning_starts: 1000
  buffer_size: 20000
  max_grad_norm: null
  lazy_rows: false
  size: 5
  target: independent
  possibility_update: none
  conservative_target: max_min
  ema_prior: true
  weight_floor: 0.0
  weight_normalisation: max
  alpha: 0.9
  action_selection: mev
  resample_below: null
  resample_patience: 100
  resample_noise: 0.01
logger:
  name: csv
protocol:
  name: paper
