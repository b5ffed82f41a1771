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
model_layers: null   # hidden layers of the state model (null: layers)
model_activation: null  # hidden activation of the state model, relu or sigmoid (null: activation)
reward_inputs: sas   # the reward model's inputs: sas, g(s, a, s') (Algorithms 3-4); ss, R(s, s') (the thesis code)
sample_aggregate: max  # the imagined targets' aggregate: max (optimistic, the thesis) or min (the code's pessimistic use_min)
plan_probability: null  # null: a planning update every plan_every env steps; p: each update uses the imagined targets instead of the real ones with probability p (the code's rl_p; plan_every unused)
min_log_std: -10.0   # clip of the Gaussian state model's log σ
max_log_std: 2.0
imagined_termination: false  # true: an imagined successor the env calls terminal (its predicate on observations, MuJoCo envs) is not bootstrapped
