# @package _global_
# The best of 64 trials of the study cartpole_dqn for env=cartpole algo=dqn: trial 19, score 343.15
# (mean greedy evaluation return over the last 0.1 of 20000 env steps, averaged over the 2 tuning seeds of seed=0).
# Use: python -m experiments.run env=cartpole algo=dqn +tuned=cartpole_dqn
# Tuned by: python -m experiments.tune name=cartpole_dqn out=outputs/tune trials=64 lanes=8 space.algo.lr=log:1e-4:3e-3 space.algo.tau=log:0.005:0.2 space.algo.gamma=0.95:0.999 space.algo.epsilon=0.01:0.2 env=cartpole algo=dqn num_seeds=2 total_steps=20000 eval_every=2000 checkpoint_every=5000
algo:
  lr: 0.0007297971547383008
  tau: 0.0070838991057640775
  gamma: 0.9749479719565723
  epsilon: 0.1317288466701123
