"""DQN: MLP Q-network, ε-greedy, MSE TD loss, soft (Polyak) target updates."""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax

from possjax import lazy_rows, optim
from possjax.agents.base import Agent
from possjax.types import ConfigError, PairingError, Transition
from possjax.hyper import config, hyper, typed
from possjax.networks import ACTIVATIONS, q_network
from possjax.rules import COUNT, FRACTION, OPTIONAL_RATE, POSITIVE, RATE, Choice, Flag, Real


@config
class DQNConfig:
    """DQN: MLP Q-network, ε-greedy, MSE TD loss, soft (Polyak) target updates."""

    name: ClassVar[str] = "dqn"
    hidden: int = hyper(128, POSITIVE, doc="width of each hidden layer")
    layers: int = hyper(1, COUNT, doc="hidden layers (the thesis gives only the width, 128); 0: a linear map")
    activation: str = hyper("relu", Choice(tuple(ACTIVATIONS)),
                            doc="hidden activation: relu, or sigmoid (most of the thesis code's networks, qnets.py)")
    lr: float = hyper(1.0e-3, RATE, traced=True, doc="Adam")
    batch_size: int = hyper(256, POSITIVE)
    gamma: float = hyper(0.99, FRACTION, traced=True)
    epsilon: float = hyper(0.1, FRACTION, traced=True, doc="ε-greedy rate")
    tau: float = hyper(0.05, Real(0.0, 1.0, low_open=True), traced=True,
                       doc="Polyak rate of the soft target update, per update (0 would freeze the target network)")
    train_every: int = hyper(5, POSITIVE, doc="env steps per update")
    learning_starts: int = hyper(1000, COUNT,
                                 doc="env steps collected (acting with the fresh network) before the first update")
    buffer_size: int = hyper(20000, POSITIVE,
                             doc="small on purpose: recent data keeps CartPole from learning to drift off the track")
    max_grad_norm: float | None = hyper(None, OPTIONAL_RATE, traced=True,
                                        doc="clip the global gradient norm before Adam (null: no clipping)")
    torso: str = hyper("mlp", Choice(("mlp", "conv")),
                       doc="mlp: the MLP reads the flat observation; conv: one 3×3 convolution (ReLU) reads an image "
                           "observation first (MinAtar's grids; env spec obs_grid)")
    conv_channels: int = hyper(16, POSITIVE, doc="torso=conv: its filters (MinAtar's DQN: 16)")
    lazy_rows: bool = hyper(False, Flag(), doc="one-hot observations only (DeepSea): the gradient, Adam and the Polyak "
                            "target touch only the first layer's rows a batch reads (lazy Adam, an exact lazy target; "
                            "possjax/lazy_rows.py); false: dense Adam over every row")


CONFIGS = {"dqn": DQNConfig}


# Every numeric hyperparameter of dqn.yaml is read whenever it is set (see possjax.agents.base).
READ_ONLY_WITH = {}


class DQNState(NamedTuple):
    params: dict
    target_params: dict
    opt_state: optax.OptState
    rows: lazy_rows.RowClock | None = None  # with lazy_rows, else None (the state as it always was)


def check(spec, cfg) -> None:
    cfg = typed(CONFIGS, cfg)
    if not spec.discrete:
        raise PairingError(
            f"algo={cfg.name} needs a discrete action space, but env={spec.name} has a "
            f"{spec.describe_actions()} action space."
        )
    if cfg.torso == "conv" and spec.obs_grid is None:
        raise ConfigError(f"algo.torso=conv reads an image observation, but env={spec.name}'s is not one (gymnax's "
                          "MinAtar games' are); set algo.torso=mlp.")
    if cfg.lazy_rows and spec.one_hot_size is None:
        raise ConfigError(f"algo.lazy_rows=true trains a one-hot observation's first layer row by row, but env="
                          f"{spec.name}'s observation is not one-hot (env=deep_sea's is); set algo.lazy_rows=false.")


def epsilon_greedy(key: jax.Array, greedy_action: jax.Array, num_actions: int, epsilon: float) -> jax.Array:
    """With probability ε a uniformly random action, else the greedy one."""
    u = jax.random.uniform(key, (2,))  # one draw for both choices: RNG calls dominate tiny CPU steps
    random_action = jnp.minimum((u[1] * num_actions).astype(jnp.int32), num_actions - 1)
    return jnp.where(u[0] < epsilon, random_action, greedy_action).astype(jnp.int32)


def td_target(reward, terminated, next_value, gamma):
    """r + γ V(s'), bootstrapping through truncation but not through termination."""
    return reward + gamma * (1.0 - terminated.astype(jnp.float32)) * next_value


def make(spec, cfg) -> Agent:
    cfg = typed(CONFIGS, cfg)
    net = q_network(cfg, spec.num_actions, spec)
    optimiser = optim.adam(cfg)
    gamma, tau, epsilon = cfg.gamma, cfg.tau, cfg.epsilon
    rows = lazy_rows.of(spec, cfg)

    def init(key):
        params = net.init(key, jnp.zeros(spec.obs_shape, jnp.float32))
        return DQNState(params, params, optimiser.init(params), rows.init())

    def act(state, obs, key, explore):
        greedy = jnp.argmax(net.apply(state.params, obs), axis=-1)
        return epsilon_greedy(key, greedy, spec.num_actions, epsilon) if explore else greedy.astype(jnp.int32)

    def update(state, batch: Transition, key):
        next_q = net.apply(rows.target(state, batch, tau), batch.next_obs).max(axis=-1)
        target = jax.lax.stop_gradient(td_target(batch.reward, batch.terminated, next_q, gamma))

        def loss_fn(params):
            q = net.apply(params, batch.obs)
            q_taken = jnp.take_along_axis(q, batch.action[:, None].astype(jnp.int32), axis=-1)[:, 0]
            return jnp.mean((q_taken - target) ** 2), q_taken

        (loss, q_taken), grads = rows.value_and_grad(loss_fn, state.params, batch.obs)
        return rows.learn(optimiser.update, state, grads, tau), {"loss": loss, "q_mean": q_taken.mean()}

    return Agent(init=init, act=act, update=update)
