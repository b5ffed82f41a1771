# GENERATED from possjax.agents.ensemble.BootDQNConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# Bootstrapped DQN with randomized prior functions: the ensemble agent with bsuite 0.3.6's `boot_dqn`
# baseline settings (its JAX `boot_dqn` agent, `default_agent`): 20 members, prior scale 5,
# two hidden layers of 50, Adam 1e-3, batches of 128, an update every env step from 128 transitions on, a
# replay of 10,000, γ 0.99, no ε, mask probability 1 (so no masks), a new acting member each episode.
# bsuite copies each target every 4 updates; here the target follows by Polyak averaging at τ = 1/4 per
# update (the lazy-rows path, possjax/lazy_rows.py, follows a constant rate exactly).
name: boot_dqn
hidden: 50                    # width of each hidden layer
layers: 2                     # hidden layers (the thesis gives only the width, 128); 0: a linear map
activation: relu              # hidden activation: relu, or sigmoid (most of the thesis code's networks, qnets.py)
lr: 0.001                     # [sweepable] Adam
batch_size: 128
gamma: 0.99                   # [sweepable]
epsilon: 0.0                  # [sweepable] ε-greedy rate
tau: 0.25                     # [sweepable] Polyak rate of the soft target update, per update (0 would freeze the target network)
train_every: 1                # env steps per update
learning_starts: 128          # env steps collected (acting with the fresh network) before the first update
buffer_size: 10000            # small on purpose: recent data keeps CartPole from learning to drift off the track
max_grad_norm: null           # [sweepable] clip each member's gradient norm before Adam (null: no clipping)
torso: mlp                    # mlp: the MLP reads the flat observation; conv: one 3×3 convolution (ReLU) reads an image observation first (MinAtar's grids; env spec obs_grid)
conv_channels: 16             # torso=conv: its filters (MinAtar's DQN: 16)
lazy_rows: false              # one-hot observations only (DeepSea): the gradient, Adam and the Polyak target touch only the first layer's rows a batch reads (lazy Adam, an exact lazy target; possjax/lazy_rows.py); false: dense Adam over every row
size: 20                      # ensemble members N, each with its own init, target network and Adam state
target: independent           # independent: y_i = r + γ max_a' Q_i⁻(s',a') (4.1.1); conservative: r + γ max_a' min_j Q_j⁻(s',a') (4.1.2)
possibility_update: none      # bayes: p_i ← p_i ℓ_i / max_j p_j ℓ_j, ℓ_i = exp(-L_i); ema: max(α p_i_old, bayes) (4.2); none: p = 1; avg_likelihood_ema: clip((1-α) p_i + α ℓ_i / mean_j ℓ_j, 0.1, 1) (the thesis code's unused option)
conservative_target: max_min  # target=conservative: max_min, max_a' min_j Q_j⁻(s',a') (4.1.2); min_max, min_j max_a' Q_j⁻(s',a') (the thesis code)
ema_prior: true               # possibility_update=ema: true, max(α p_i_old, p_i ℓ_i / max_j p_j ℓ_j) (4.2); false, min(max(α p_i_old, ℓ_i / max_j p_j ℓ_j), 1), the prior dropped (the thesis code)
weight_floor: 0.0             # [sweepable] every weight is raised to at least this after each update (the thesis code: 0.001); 0: no floor (1 would pin every weight at 1)
weight_normalisation: max     # after each update the weights are divided by their max (max p = 1, Ch. 4) or by their sum (sum; the thesis code's normalise option)
alpha: 0.9                    # [sweepable] EMA floor: no weight falls by more than a factor α per update (1 would freeze them)
action_selection: thompson    # mev: argmax_a max_i p_i Q_i(s,a) (4.3.1); vote: p-weighted majority vote (4.3.2); thompson: one member, drawn ∝ p_i each episode, acts greedily
resample_below: null          # [sweepable] θ: a member whose possibility stays below θ ...
resample_patience: 100        # [sweepable] ... for this many consecutive updates is replaced by the best member + noise, weight reset to 1 (null θ: off)
resample_noise: 0.01          # [sweepable] std of that noise, relative to each parameter array's RMS (0: an exact copy)
prior_scale: 5.0              # [sweepable] β: Q_i = f_i + β g_i, g_i a fixed random network per member (randomized prior functions); null: no prior network
mask_prob: null               # [sweepable] bootstrap masks: each transition trains member i with this probability (drawn when stored); null: every member trains on every transition
