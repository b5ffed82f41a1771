# protocol=thesis_code, algo=ensemble: Possibilistic Q-ensembles as the thesis's code ran them
# (src/experiments.py ensemble_experiment, src/loss_func.py td_loss_ensemble, src/qnets.py EnsembleDQN).
hidden: 64                    # hidden_dim=64
activation: sigmoid           # SimpleDQN: Linear, Sigmoid, Linear
batch_size: 128
train_every: 2                # update_steps=2
buffer_size: 100000           # ReplayBuffer(capacity=100_000)
learning_starts: 256          # 2 × batch_size transitions before the first update
conservative_target: min_max  # use_ensemble_min: min_j max_a' Q_j⁻(s', a')
ema_prior: false              # "mle_max_update": min(max(0.9 p_i, ℓ_i / max_j p_j ℓ_j), 1)
weight_floor: 0.001           # every weight floored at 0.001 after each update (all rules)
