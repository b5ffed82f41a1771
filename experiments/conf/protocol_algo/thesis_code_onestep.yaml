# protocol=thesis_code, algo=onestep: the code's ActorCriticLossMaxMaxFix_onestep (src/loss_func.py) in its loop.
# The Gaussian state model is the code's MeanStdPredictor; for state_model=quantile the code's quantile networks
# are one sigmoid layer predicting s' - s: add algo.model_layers=1 algo.model_activation=sigmoid algo.predict_delta=true.
defaults:
  - thesis_code_ddpg
  - _self_
plan_probability: 0.1   # rl_p=0.1: an update regresses on imagined targets with probability 0.1
reward_inputs: ss       # RewardModel(state, next_state)
quantile_tau: 0.05      # quantiles=[0.05, 0.95]
model_layers: 2         # MeanStdPredictor: two ReLU layers of 128 ...
model_activation: relu
predict_delta: false    # ... whose mean head is s' itself
min_log_std: -20.0      # its log σ clamp [-20, 2]
