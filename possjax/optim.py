"""The optimiser pieces every agent shares: Adam with optional clipping, one optimiser step, the Polyak update."""

from __future__ import annotations

import optax


def adam(cfg) -> optax.GradientTransformation:
    """Adam at `lr`, after clipping the global gradient norm to `max_grad_norm` (if set)."""
    clip = cfg.max_grad_norm
    adam = optax.adam(cfg.lr)
    return adam if clip is None else optax.chain(optax.clip_by_global_norm(clip), adam)


def step(update, params, grads, opt_state):
    """One optimiser step: (new params, new optimiser state). `update` has the signature of a
    GradientTransformation's `update(grads, state, params)`."""
    updates, opt_state = update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def polyak(online, target, tau):
    """The soft target update τ·online + (1 - τ)·target, leaf by leaf."""
    return optax.incremental_update(online, target, tau)
