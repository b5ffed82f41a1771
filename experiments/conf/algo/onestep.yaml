# One-step possibilistic model-based learning (thesis Algorithm 4, Section 5.2) on the DDPG actor-critic.
defaults:
  - ddpg
  - _self_

name: onestep
state_model: gaussian  # gaussian: mean-variance network, NLL (5.3.2); quantile: τ and 1-τ networks, pinball (5.3.1)
quantile_tau: 0.1    # quantile bounds τ and 1-τ (thesis: 0.1 and 0.9)
samples: 5           # n imagined successors per transition; the target is the max over them
plan_every: 50       # env steps between planning updates (a multiple of train_every)
model_lr: null       # state-model Adam rate (null: lr)
reward_lr: null      # reward-model Adam rate (null: lr)
predict_delta: true  # the state model predicts s' - s (true) or s' itself (false)
min_log_std: -10.0   # clip of the Gaussian state model's log σ
max_log_std: 2.0
imagined_termination: false  # true: an imagined successor the env calls terminal (its predicate on observations, MuJoCo envs) is not bootstrapped
