"""bsuite's DeepSea, as its deep-exploration experiments run it: `deep_sea` and `deep_sea_stochastic`.

An N × N grid, the agent starting top left and falling one row each step; in each cell
one action moves it right (paying 0.01 / N) and the other left, which action is which
drawn once per cell. Only the right move from the bottom-right cell pays +1, so the one
rewarding episode goes right N times in a row against the move cost: dithering finds it
in about 2^N episodes. The episode ends after N steps.

The dynamics are gymnax's port (`gymnax.environments.bsuite.DeepSea`). Two things are
bsuite's here, where gymnax has its own:

- the action mapping is bsuite's, `np.random.RandomState(mapping_seed).binomial(1, 0.5,
  [N, N])` (bsuite's sweep uses mapping_seed 42 at every size), where gymnax draws it
  from a JAX key; tests/test_deep_sea.py checks it equals bsuite's environment's and that
  both step alike, action for action;
- `deterministic=False` (`deep_sea_stochastic`, bsuite's `deep_sea_stochastic` sweep):
  the right move fails with probability 1/N and the first and last cells of the last
  row add N(0, 1) to the reward, drawn from the step's JAX key.

Bad episodes. bsuite's environment marks an episode bad the first time the agent, standing
on the diagonal (row = column, the one path to the treasure), moves left, and counts the
marked episodes as they end (its `bsuite_info()["total_bad_episodes"]`, what its analysis
scores). gymnax's state keeps the same flag (`bad_episode`). In `deep_sea` a bad episode is
exactly one that misses the treasure, so its returns tell them apart. In
`deep_sea_stochastic` they do not: the reward noise blurs the returns, and a right move
that fails drops the agent below the diagonal for good, an episode that misses the treasure
without being bad. So `deep_sea_stochastic` declares the flag as a per-episode quantity
(`spec.episode_info = ("bad_episode",)`): every step's info holds the flag of the episode
so far, and the training loop logs its value at each episode's end, a `bad_episode` column
of metrics.csv. `deep_sea` declares nothing, so its steps, programs and logs are unchanged.

Observations are the index of the agent's cell, row · N + column, and -1 once the
episode has ended (bsuite's all-zero grid): `spec.one_hot_size` = N², so the buffer
holds one int32 and a network's first layer reads one weight row (`possjax.networks`).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from possjax.envs.gymnax_env import GymnaxEnv

BSUITE_MAPPING_SEED = 42  # bsuite/experiments/deep_sea/sweep.py: every size, mapping_seed 42
EPISODE_INFO = ("bad_episode",)  # deep_sea_stochastic's per-episode quantity, logged in metrics.csv


def bsuite_action_mapping(size: int, mapping_seed: int = BSUITE_MAPPING_SEED) -> np.ndarray:
    """bsuite's action mapping [size, size]: in cell (row, column) the action equal to it moves right."""
    return np.random.RandomState(mapping_seed).binomial(1, 0.5, [size, size])


class DeepSea(GymnaxEnv):
    """bsuite's DeepSea of `size` (see the module docstring)."""

    def __init__(self, size: int = 10, mapping_seed: int = BSUITE_MAPPING_SEED, deterministic: bool = True,
                 name: str = "deep_sea"):
        if not (isinstance(size, int) and size >= 2):
            raise ValueError(f"env.size must be an integer of at least 2, got {size!r}.")
        super().__init__("DeepSea-bsuite", size=size)
        self.gymnax_env.action_mapping = jnp.asarray(bsuite_action_mapping(size, mapping_seed), jnp.int32)
        self._params = self._params.replace(deterministic=bool(deterministic))
        self.spec = dataclasses.replace(self.spec, name=name, episode_info=() if deterministic else EPISODE_INFO)

    def step_info(self, env_state, params):
        """bsuite's bad-episode flag of the episode so far (see the module docstring), where the spec declares it."""
        return {"bad_episode": env_state.bad_episode} if self.spec.episode_info else {}


def make_deep_sea(size: int = 10, mapping_seed: int = BSUITE_MAPPING_SEED) -> DeepSea:
    return DeepSea(size, mapping_seed, deterministic=True, name="deep_sea")


def make_deep_sea_stochastic(size: int = 10, mapping_seed: int = BSUITE_MAPPING_SEED) -> DeepSea:
    return DeepSea(size, mapping_seed, deterministic=False, name="deep_sea_stochastic")
