# GENERATED from possjax.agents.dqn.DQNConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# DQN: MLP Q-network, ε-greedy, MSE TD loss, soft (Polyak) target updates.
name: dqn
hidden: 128            # width of each hidden layer
layers: 1              # hidden layers (the thesis gives only the width, 128); 0: a linear map
activation: relu       # hidden activation: relu, or sigmoid (most of the thesis code's networks, qnets.py)
lr: 0.001              # [sweepable] Adam
batch_size: 256
gamma: 0.99            # [sweepable]
epsilon: 0.1           # [sweepable] ε-greedy rate
tau: 0.05              # [sweepable] Polyak rate of the soft target update, per update (0 would freeze the target network)
train_every: 5         # env steps per update
learning_starts: 1000  # env steps collected (acting with the fresh network) before the first update
buffer_size: 20000     # small on purpose: recent data keeps CartPole from learning to drift off the track
max_grad_norm: null    # [sweepable] clip the global gradient norm before Adam (null: no clipping)
torso: mlp             # mlp: the MLP reads the flat observation; conv: one 3×3 convolution (ReLU) reads an image observation first (MinAtar's grids; env spec obs_grid)
conv_channels: 16      # torso=conv: its filters (MinAtar's DQN: 16)
lazy_rows: false       # one-hot observations only (DeepSea): the gradient, Adam and the Polyak target touch only the first layer's rows a batch reads (lazy Adam, an exact lazy target; possjax/lazy_rows.py); false: dense Adam over every row
