name: ensemble
# Possibilistic Q-ensembles (thesis Chapter 4, Algorithm 2). Network, optimiser and schedule mirror dqn.yaml.
size: 5                       # ensemble members N, each with its own init, target network and Adam state
target: conservative          # independent: y_i = r + γ max_a' Q_i⁻(s',a') (4.1.1); conservative: r + γ max_a' min_j Q_j⁻(s',a') (4.1.2)
possibility_update: ema       # bayes: p_i ← p_i ℓ_i / max_j p_j ℓ_j, ℓ_i = exp(-L_i); ema: max(α p_i_old, bayes) (4.2); none: p = 1
alpha: 0.9                    # EMA floor: no weight falls by more than a factor α per update
action_selection: mev         # mev: argmax_a max_i p_i Q_i(s,a) (4.3.1); vote: p-weighted majority vote (4.3.2)
layout: wide                  # member axis as plain matmuls (wide / block-diagonal); batched or vmap: same numbers, slower on CPU
hidden: 128          # width of each hidden layer
layers: 1            # hidden layers (the thesis gives only the width, 128)
lr: 1.0e-3
batch_size: 256
gamma: 0.99
epsilon: 0.1         # ε-greedy rate, on top of the action rule
tau: 0.005           # Polyak rate of the soft target update, per update
train_every: 5       # env steps per update
learning_starts: 1000  # env steps of random-policy warm-up before the first update
buffer_size: 100000
max_grad_norm: null   # clip each member's gradient norm before Adam (null: no clipping)
