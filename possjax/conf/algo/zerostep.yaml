# GENERATED from possjax.agents.model_based.ZeroStepConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# Zero-step possibilistic model-based learning (thesis Algorithm 3, Section 5.1) on the DDPG actor-critic.
name: zerostep
hidden: 128                  # width of each hidden layer (actor, critic; and the models of zerostep/onestep)
layers: 1                    # hidden layers (the thesis gives only the width, 128; 1 matches dqn.yaml, see the report); 0: a linear map
activation: relu             # hidden activation of every network: relu, or sigmoid (the thesis code's actor, critic, reward and quantile models)
lr: 0.001                    # [sweepable] Adam, actor and critic
actor_lr: null               # [sweepable] null: lr
critic_lr: null              # [sweepable] null: lr
batch_size: 256
gamma: 0.99                  # [sweepable]
tau: 0.005                   # [sweepable] Polyak rate of the soft target updates (actor and critic), per update
target_update: update        # when the Polyak update happens: update (after every update) or episode (once per finished episode, the thesis code)
actor_output: tanh           # tanh: μ(s) = mid + half·tanh(net(s)), noise clipped to the box; linear: net(s), unclipped (the thesis code; the env clamps ctrl)
noise: 0.1                   # [sweepable] Gaussian exploration noise std, as a fraction of the action half-range; clipped to the box
target_actor: true           # bootstrap with the target actor μ⁻ (DDPG); false: the online actor μ_φ (Algorithms 3-4)
train_every: 10              # env steps per update
learning_starts: 1000        # env steps collected (by the untrained actor plus noise) before the first update
buffer_size: 100000
max_grad_norm: null          # [sweepable] clip the global gradient norm before Adam (null: no clipping)
state_model: gaussian        # gaussian: mean-variance network, NLL (5.3.2); quantile: τ and 1-τ networks, pinball (5.3.1)
quantile_tau: 0.1            # [sweepable] quantile bounds τ and 1-τ (thesis: 0.1 and 0.9)
samples: 5                   # n imagined successors per transition; the target is the max over them
plan_every: 50               # env steps between planning updates (a multiple of train_every)
model_lr: null               # [sweepable] state-model Adam rate (null: lr)
reward_lr: null              # [sweepable] reward-model Adam rate (null: lr)
predict_delta: true          # the state model predicts s' - s (true) or s' itself (false)
model_layers: null           # hidden layers of the state model (null: layers)
model_activation: null       # hidden activation of the state model, relu or sigmoid (null: activation)
reward_inputs: sas           # the reward model's inputs: sas, g(s, a, s') (Algorithms 3-4); ss, R(s, s') (the thesis code)
sample_aggregate: max        # the imagined targets' aggregate: max (optimistic, the thesis) or min (the code's pessimistic use_min)
plan_probability: null       # [sweepable] null: a planning update every plan_every env steps; p: each update uses the imagined targets instead of the real ones with probability p (the code's rl_p; plan_every unused)
min_log_std: -10.0           # [sweepable] clip of the Gaussian state model's log σ
max_log_std: 2.0             # [sweepable]
imagined_termination: false  # true: an imagined successor the env calls terminal (its predicate on observations, MuJoCo envs) is not bootstrapped
neighbours: 5                # K neighbour states drawn uniformly from the ε-ball around each sampled state
radius: 0.01                 # [sweepable] ε; Figure B.6: 0.01 beats 0.05 on Hopper
neighbourhood: ball          # where the K neighbours are drawn: ball, the Euclidean ε-ball; cube, s + [-ε, ε]^d (the thesis code)
neighbour_actor: online      # a*_k from the online actor μ_φ (Algorithm 3 line 27) or the target actor μ⁻ (target, the thesis code)
zerostep_q_at: neighbour     # regress Q(s*, a*) (Section 5.1, default) or Q(s, a) (Algorithm 3 line 36: "real")
neighbour_max: false         # with zerostep_q_at=real: true, one target per (s, a), the max over neighbours too (the thesis code); false, the mean over neighbours of the squared errors
