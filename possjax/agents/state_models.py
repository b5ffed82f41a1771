"""State models of P(s' | s, a) for the model-based agents (thesis Section 5.3).

- `gaussian` (Section 5.3.2): one network gives μ(s, a) and log σ(s, a) (diagonal),
  trained by the NLL  Σ_d log σ_d + (s'_d - μ_d)² / (2σ_d²); samples μ + σ ε.
- `quantile` (Section 5.3.1): two networks (one parameter set each, stacked and
  vmapped) give the τ and 1-τ quantiles (τ = `quantile_tau`, 0.1: the thesis's
  bounds 0.1 and 0.9), each trained by the pinball loss; samples are uniform
  between them, q_τ + (q_{1-τ} - q_τ) u, u ~ U(0, 1)^d: every state in the box is
  fully possible.

`predict_delta: true` (default) parameterises the location as s + net(s, a) (for
quantiles: both bounds), a reparameterisation of the same model class that is much
easier to fit than s' itself; `false` is the literal one. `model_layers` and
`model_activation` (null: `layers`, `activation`) give the state model its own
hidden layers and activation (the thesis code's Gaussian model: 2 ReLU layers;
protocol=thesis_code sets them, docs/guides/thesis-code.md).

A state model knows nothing of the agent: `StateModel` is its four functions.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from possjax.networks import concat, mlp

KINDS = ("gaussian", "quantile")


class StateModel(NamedTuple):
    init: Callable  # key -> params
    loss: Callable  # (params, obs[B, d], action[B, A], next_obs[B, d]) -> scalar
    sample: Callable  # (params, obs[..., d], action[..., A], key, n) -> next obs [n, ..., d]
    predict: Callable  # (params, obs[..., d], action[..., A]) -> point prediction of s' (mean; quantiles: midpoint)


def normal(key, shape):
    """Standard normal samples by Box-Muller: exact, and on CPU ~10x faster than
    `jax.random.normal` (whose inverse-erf transform dominated the planning update)."""
    size = math.prod(shape)
    u = jax.random.uniform(key, (2, (size + 1) // 2), jnp.float32, minval=jnp.finfo(jnp.float32).tiny)
    radius, angle = jnp.sqrt(-2.0 * jnp.log(u[0])), (2.0 * jnp.pi) * u[1]
    return jnp.concatenate([radius * jnp.cos(angle), radius * jnp.sin(angle)])[:size].reshape(shape)


def pinball(target, prediction, tau):
    """The quantile (pinball) loss max((τ - 1) e, τ e) of the error e = target - prediction."""
    error = target - prediction
    return jnp.maximum((tau - 1.0) * error, tau * error)


def gaussian_nll(next_obs, mean, log_std):
    """Σ_d log σ_d + (s'_d - μ_d)² / (2 σ_d²), Section 5.3.2 (without the constant)."""
    return jnp.sum(log_std + 0.5 * ((next_obs - mean) * jnp.exp(-log_std)) ** 2, axis=-1)


def state_model(spec, cfg) -> StateModel:
    """The config's state model (`state_model`) on the env's observations."""
    own = {"layers": cfg.model_layers, "activation": cfg.model_activation}  # null: the shared ones
    cfg = dataclasses.replace(cfg, **{k: v for k, v in own.items() if v is not None})
    return (gaussian if cfg.state_model == "gaussian" else quantile)(spec, cfg)


def example_input(spec):
    """A zero (s, a), the networks' example input."""
    return concat(jnp.zeros(spec.obs_shape, jnp.float32), jnp.zeros((spec.action_dim,), jnp.float32))


def location_offset(cfg) -> Callable:
    """obs -> what the network's location output is added to: s (predict_delta) or 0."""
    delta = bool(cfg.predict_delta)
    return lambda obs: obs if delta else 0.0


def gaussian(spec, cfg) -> StateModel:
    """μ(s, a) and log σ(s, a) (clipped to [min_log_std, max_log_std]) from one network; NLL."""
    dim = spec.obs_shape[-1]
    offset = location_offset(cfg)
    lo_log_std, hi_log_std = cfg.min_log_std, cfg.max_log_std
    net = mlp(cfg, 2 * dim)

    def head(params, obs, action):
        out = net.apply(params, concat(obs, action))
        mean, log_std = out[..., :dim], out[..., dim:]
        return offset(obs) + mean, jnp.clip(log_std, lo_log_std, hi_log_std)

    def loss(params, obs, action, next_obs):
        mean, log_std = head(params, obs, action)
        return jnp.mean(gaussian_nll(next_obs, mean, log_std))

    def sample(params, obs, action, key, n):
        mean, log_std = head(params, obs, action)
        return mean + jnp.exp(log_std) * normal(key, (n, *mean.shape))

    example = example_input(spec)
    return StateModel(lambda key: net.init(key, example), loss, sample, lambda *x: head(*x)[0])


def quantile(spec, cfg) -> StateModel:
    """The τ and 1-τ quantiles of s' from two networks (params stacked on a leading axis of 2); pinball."""
    dim = spec.obs_shape[-1]
    offset = location_offset(cfg)
    tau = cfg.quantile_tau
    taus = jnp.array([tau, 1.0 - tau], jnp.float32)
    net = mlp(cfg, dim)

    def bounds(params, obs, action):
        """[2, ..., d]: the τ and the 1-τ quantile, one network each."""
        x = concat(obs, action)
        return offset(obs) + jax.vmap(net.apply, in_axes=(0, None))(params, x)

    def loss(params, obs, action, next_obs):
        q = bounds(params, obs, action)
        per_net = pinball(next_obs[None], q, taus[:, None, None]).sum(-1).mean(-1)  # [2]
        return per_net.sum()  # the two networks' losses; their parameters are disjoint

    def sample(params, obs, action, key, n):
        lo, hi = bounds(params, obs, action)
        return lo + (hi - lo) * jax.random.uniform(key, (n, *lo.shape), lo.dtype)

    def predict(params, obs, action):
        return bounds(params, obs, action).mean(0)

    example = example_input(spec)
    return StateModel(lambda key: jax.vmap(lambda k: net.init(k, example))(jax.random.split(key, 2)), loss, sample,
                      predict)
