"""The types every layer shares: the errors a config can raise and the transition the loop stores.

The ground floor of possjax: it imports nothing of possjax, so any module (the buffer, the devices,
the agents, the loop) can use these without depending on the layers above it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax


class ConfigError(ValueError):
    """A configuration that cannot run; raised before any compile."""


class PairingError(ConfigError):
    """An algo that cannot run on an env at all (its action space, its observations), whatever the other settings;
    `possjax.config.check_config` adds the pairs that do run (`possjax.pairings`)."""


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array  # the true next observation, also when the episode ended
    terminated: jax.Array  # bool: no bootstrapping past this transition
    truncated: jax.Array  # bool: time limit hit; bootstrap from next_obs
    # Bootstrap masks, [members] bool, drawn when the transition is stored, for an agent that asks for them
    # (`Agent.replay_mask`); None, no leaf at all, for every other agent.
    mask: jax.Array | None = None
