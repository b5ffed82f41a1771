# protocol=thesis_code, algo=ddpg: the thesis code's actor-critic (src/experiments.py possibilistic_model_exp with
# next_state_sample="null", src/training_loop.py training_loop_ac, src/qnets.py Actor and SimpleCritic): the
# model-based agents' loop without planning, the DDPG baseline of its figures.
activation: sigmoid      # Actor (= SimpleDQN) and SimpleCritic: Linear, Sigmoid, Linear
actor_output: linear     # no tanh; exploration noise N(0, 0.1²) added unclipped (the env clamps ctrl)
batch_size: 128
train_every: 1           # an update after every env step (but the episode's last)
target_update: episode   # soft update once per finished episode ...
tau: 0.1                 # ... at rate 0.1 (tau_soft_update)
learning_starts: 128     # batch_size transitions before the first update
