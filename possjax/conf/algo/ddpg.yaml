# GENERATED from possjax.agents.ddpg.DDPGConfig by `python -m possjax.agents`: edit the dataclass, not this file.
# DDPG (the thesis's continuous-action baseline): tanh actor scaled to the action box, critic Q(s, a).
name: ddpg
hidden: 128            # width of each hidden layer (actor, critic; and the models of zerostep/onestep)
layers: 1              # hidden layers (the thesis gives only the width, 128; 1 matches dqn.yaml, see the report); 0: a linear map
activation: relu       # hidden activation of every network: relu, or sigmoid (the thesis code's actor, critic, reward and quantile models)
lr: 0.001              # [sweepable] Adam, actor and critic
actor_lr: null         # [sweepable] null: lr
critic_lr: null        # [sweepable] null: lr
batch_size: 256
gamma: 0.99            # [sweepable]
tau: 0.005             # [sweepable] Polyak rate of the soft target updates (actor and critic), per update
target_update: update  # when the Polyak update happens: update (after every update) or episode (once per finished episode, the thesis code)
actor_output: tanh     # tanh: μ(s) = mid + half·tanh(net(s)), noise clipped to the box; linear: net(s), unclipped (the thesis code; the env clamps ctrl)
noise: 0.1             # [sweepable] Gaussian exploration noise std, as a fraction of the action half-range; clipped to the box
target_actor: true     # bootstrap with the target actor μ⁻ (DDPG); false: the online actor μ_φ (Algorithms 3-4)
train_every: 10        # env steps per update
learning_starts: 1000  # env steps collected (by the untrained actor plus noise) before the first update
buffer_size: 100000
max_grad_norm: null    # [sweepable] clip the global gradient norm before Adam (null: no clipping)
