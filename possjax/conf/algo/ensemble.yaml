# GENERATED from possjax.agents.ensemble.EnsembleConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# Possibilistic Q-ensembles (thesis Chapter 4, Algorithm 2). Network, optimiser and schedule as dqn's.
name: ensemble
hidden: 128                   # width of each hidden layer
layers: 1                     # hidden layers (the thesis gives only the width, 128); 0: a linear map
activation: relu              # hidden activation: relu, or sigmoid (most of the thesis code's networks, qnets.py)
lr: 0.001                     # [sweepable] Adam
batch_size: 256
gamma: 0.99                   # [sweepable]
epsilon: 0.1                  # [sweepable] ε-greedy rate
tau: 0.05                     # [sweepable] Polyak rate of the soft target update, per update (0 would freeze the target network)
train_every: 5                # env steps per update
learning_starts: 1000         # env steps collected (acting with the fresh network) before the first update
buffer_size: 20000            # small on purpose: recent data keeps CartPole from learning to drift off the track
max_grad_norm: null           # [sweepable] clip each member's gradient norm before Adam (null: no clipping)
torso: mlp                    # mlp: the MLP reads the flat observation; conv: one 3×3 convolution (ReLU) reads an image observation first (MinAtar's grids; env spec obs_grid)
conv_channels: 16             # torso=conv: its filters (MinAtar's DQN: 16)
lazy_rows: false              # one-hot observations only (DeepSea): the gradient, Adam and the Polyak target touch only the first layer's rows a batch reads (lazy Adam, an exact lazy target; possjax/lazy_rows.py); false: dense Adam over every row
size: 5                       # ensemble members N, each with its own init, target network and Adam state
target: conservative          # independent: y_i = r + γ max_a' Q_i⁻(s',a') (4.1.1); conservative: r + γ max_a' min_j Q_j⁻(s',a') (4.1.2)
possibility_update: ema       # bayes: p_i ← p_i ℓ_i / max_j p_j ℓ_j, ℓ_i = exp(-L_i); ema: max(α p_i_old, bayes) (4.2); none: p = 1; avg_likelihood_ema: clip((1-α) p_i + α ℓ_i / mean_j ℓ_j, 0.1, 1) (the thesis code's unused option)
conservative_target: max_min  # target=conservative: max_min, max_a' min_j Q_j⁻(s',a') (4.1.2); min_max, min_j max_a' Q_j⁻(s',a') (the thesis code)
ema_prior: true               # possibility_update=ema: true, max(α p_i_old, p_i ℓ_i / max_j p_j ℓ_j) (4.2); false, min(max(α p_i_old, ℓ_i / max_j p_j ℓ_j), 1), the prior dropped (the thesis code)
weight_floor: 0.0             # [sweepable] every weight is raised to at least this after each update (the thesis code: 0.001); 0: no floor (1 would pin every weight at 1)
weight_normalisation: max     # after each update the weights are divided by their max (max p = 1, Ch. 4) or by their sum (sum; the thesis code's normalise option)
alpha: 0.9                    # [sweepable] EMA floor: no weight falls by more than a factor α per update (1 would freeze them)
action_selection: mev         # mev: argmax_a max_i p_i Q_i(s,a) (4.3.1); vote: p-weighted majority vote (4.3.2); thompson: one member, drawn ∝ p_i each episode, acts greedily
resample_below: null          # [sweepable] θ: a member whose possibility stays below θ ...
resample_patience: 100        # [sweepable] ... for this many consecutive updates is replaced by the best member + noise, weight reset to 1 (null θ: off)
resample_noise: 0.01          # [sweepable] std of that noise, relative to each parameter array's RMS (0: an exact copy)
prior_scale: null             # [sweepable] β: Q_i = f_i + β g_i, g_i a fixed random network per member (randomized prior functions); null: no prior network
mask_prob: null               # [sweepable] bootstrap masks: each transition trains member i with this probability (drawn when stored); null: every member trains on every transition
