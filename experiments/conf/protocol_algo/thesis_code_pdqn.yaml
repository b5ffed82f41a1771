# protocol=thesis_code, algo=pdqn: MV-PDQN as the thesis's code ran it (src/experiments.py mean_var_experiment,
# src/run_exp_1.py, src/loss_func.py distributional_qn_loss). Keys not set here are as in algo/pdqn.yaml.
loss: mse_var          # its "Dkl" loss: (μ - y)² + σ², the target variance unused
hidden: 64             # hidden_dim=64 (run_exp_1.py); one ReLU layer as MeanVarianceQNetwork
lr: 1.0e-2             # Adam(lr=1e-2)
train_every: 3         # update_steps=3 (an update when the episode's step count % 3 == 1)
buffer_size: 1000000   # ReplayBuffer()'s default capacity
learning_starts: 512   # 2 × batch_size transitions before the first update (the code acts uniformly at random there)
