# GENERATED from possjax.agents.atomic.AtomicConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# Tabular possibilistic atomic Q-learning (thesis Section 3.1); needs a one-hot tabular env (env=two_state).
# The schedule is online tabular Q-learning through the replay loop: every update sees exactly the latest
# transition (train_every = batch_size = buffer_size = learning_starts = 1).
name: atomic
atoms: 51            # N atoms equally spaced in [v_min, v_max]
v_min: 0.0           # [sweepable]
v_max: 5.0           # [sweepable] above max Q* = 4 of two_state, so the optimistic top atom is never the truth itself
sigma: 3.0           # [sweepable] Gaussian-kernel width σ; on two_state σ <= 1 (and σ = 100) are trapped, see tests/test_atomic.py
alpha: 0.9           # [sweepable] EMA floor: a possibility never drops below α times its old value (Section 3.1.2)
epsilon: 0.0         # [sweepable] ε-greedy on top of max-expected-value action selection; 0 = the greedy policy of Figure B.5
aggregate: sum       # support of a source atom over target atoms: "sum" (thesis) or "max" (maxitive variant)
gamma: 0.5           # [sweepable] Figure B.4
train_every: 1       # env steps per update
batch_size: 1
buffer_size: 1
learning_starts: 1
sigma_scaling: none  # none; count: kernel width σ/√(1 + N(s,a)) for a pair updated N times before
