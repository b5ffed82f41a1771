name: dqn
hidden: 128          # width of each hidden layer
layers: 1            # hidden layers (the thesis gives only the width, 128)
activation: relu     # hidden activation: relu, or sigmoid (most of the thesis code's networks, qnets.py)
lr: 1.0e-3
batch_size: 256
gamma: 0.99
epsilon: 0.1         # ε-greedy rate
tau: 0.05             # Polyak rate of the soft target update, per update
train_every: 5       # env steps per update
learning_starts: 1000  # env steps collected (acting with the fresh network) before the first update
buffer_size: 20000    # small on purpose: recent data keeps CartPole from learning to drift off the track
max_grad_norm: null   # clip the global gradient norm before Adam (null: no clipping)
