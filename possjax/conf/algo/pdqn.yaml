# GENERATED from possjax.agents.pdqn.PDQNConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# Mean–Variance Possibilistic DQN (thesis Section 3.2, Algorithm 1); shares DQN's loop settings.
name: pdqn
hidden: 128             # width of each hidden layer
layers: 1               # hidden layers (the thesis gives only the width, 128); 0: a linear map
activation: relu        # hidden activation: relu, or sigmoid (most of the thesis code's networks, qnets.py)
lr: 0.001               # [sweepable] Adam
batch_size: 256
gamma: 0.99             # [sweepable]
epsilon: 0.1            # [sweepable] ε-greedy rate
tau: 0.05               # [sweepable] Polyak rate of the soft target update, per update (0 would freeze the target network)
train_every: 5          # env steps per update
learning_starts: 1000   # env steps collected (acting with the fresh network) before the first update
buffer_size: 20000      # small on purpose: recent data keeps CartPole from learning to drift off the track
max_grad_norm: null     # [sweepable] clip the global gradient norm before Adam (null: no clipping)
torso: mlp              # mlp: the MLP reads the flat observation; conv: one 3×3 convolution (ReLU) reads an image observation first (MinAtar's grids; env spec obs_grid)
conv_channels: 16       # torso=conv: its filters (MinAtar's DQN: 16)
lazy_rows: false        # one-hot observations only (DeepSea): the gradient, Adam and the Polyak target touch only the first layer's rows a batch reads (lazy Adam, an exact lazy target; possjax/lazy_rows.py); false: dense Adam over every row
loss: kl                # kl (the thesis's choice) or w2; the thesis code's "Dkl" is mse_var, (μ - μ_tgt)² + σ², and its "Wasserstein" is nll, the Gaussian NLL ½ log 2πσ² + (μ_tgt - μ)²/2σ² (both ignore σ²_tgt)
action_selection: mev   # mev: q* = (μ + √(μ² + 4σ²))/2 (thesis); mev_sup: q*·f(q*), the supremum itself; mev_sup_relative: b + sup_q (q-b) f(q), b = min_a μ(s,a) (shift-invariant); logvar: μ + β log σ²; std: μ + β σ (defined in the thesis code, unused by it); greedy: μ
beta: 0.25              # [sweepable] weight of log σ² (logvar) or σ (std) (thesis: 0.25, 0.5; its code also ran -0.25 and 0); negative values (pessimism) are meaningful
var_floor: 0.01         # [sweepable] floor of the target variance (it is 0 at terminal transitions)
variance_scaling: none  # none; count: target variance × 1/(1 + N̂(s,a)), N̂ a hashed pseudo-count (possjax/counts.py)
count_bits: 12          # variance_scaling=count: SimHash bits, a table of 2^bits × actions counts
