"""A trained policy out of a run directory: one seed's greedy action, as evaluation takes it.

    policy = possjax.load_policy("outputs/cartpole-dqn/<date-time>", seed=0)
    action = policy(obs)             # one observation [*obs_shape] -> one action ([] or [action_dim])
    actions = policy(observations)   # a batch [B, *obs_shape] -> B actions ([B] or [B, action_dim])

The state is the run's latest intact checkpoint, found and verified as `resume=` finds it
(`possjax.checkpoint.latest`: a damaged newer checkpoint is skipped with a warning that names it and the one
used instead), and checked against the run's config.yaml as resume checks it. A run that is still training may
remove a checkpoint (`keep_checkpoints`) between its choice and its reading: the newest one then is read. The action is the agent's own
greedy action, `agent.act(state, obs, key, explore=False)`, the one its evaluations (eval.csv) measure:
DQN's argmax Q, PDQN's action rule (mev, logvar, ...), the ensembles' (maximum expected value or weighted
vote), the actor of DDPG and of the model-based agents. No agent's greedy action draws on its key
(tests/test_policy.py checks every algo), so the policy passes a fixed one.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from possjax import checkpoint, sweep
from possjax.types import ConfigError
from possjax.config import check_record, load_saved_config
from possjax.envs import EnvSpec
from possjax.programs import Loop
from possjax.train import seed_key, seed_keys

ACT_KEY = 0  # the key every greedy action gets (none uses it)
READ_ATTEMPTS = 10  # checkpoints a live run may rotate away under one load before it gives up


@dataclasses.dataclass(frozen=True)
class Policy:
    """One seed's greedy policy: `policy(obs)` is `act(obs)`, jitted, for one observation or a batch."""

    act: Callable[[Any], jax.Array]
    spec: EnvSpec  # the env's observation shape and action space
    obs_dtype: np.dtype
    env: str
    algo: str
    seed: int
    step: int  # env steps per seed at the checkpoint
    checkpoint: Path
    config_sha256: str | None  # of the experiment, as the checkpoint's meta.json records it

    def __call__(self, obs) -> jax.Array:
        return self.act(obs)


def load_policy(run_dir: str | Path, seed: int = 0) -> Policy:
    """Seed `seed`'s greedy policy from the latest intact checkpoint of the run in `run_dir`.

    Raises ConfigError for a missing directory, one that holds no run (or a sweep's folder: its variants'
    directories hold the runs), a run without a completed checkpoint, one whose every checkpoint is damaged
    (a damaged newest one falls back to the previous intact one with a CheckpointWarning, as resume does),
    a config.yaml changed since the checkpoint, and a seed the run does not have.
    """
    run_dir = Path(run_dir)
    if sweep.is_sweep_dir(run_dir) and not (run_dir / "config.yaml").is_file():
        variants = sorted(p.name for p in run_dir.iterdir() if (p / "config.yaml").is_file())
        raise ConfigError(f"{run_dir} is a sweep's folder; a policy is one run's: load one of its variants, "
                          f"{', '.join(variants) or '(none written yet)'}.")
    cfg = load_saved_config(str(run_dir), what="run directory")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < cfg.num_seeds:
        raise ConfigError(f"seed={seed!r} is not a seed of {run_dir}: the run has {cfg.num_seeds} seeds "
                          f"(0 to {cfg.num_seeds - 1}).")
    loop = Loop.of(cfg)
    inputs = sweep.inputs(loop.algo_cfg)  # the values the training program took as its inputs
    lanes = {k: np.repeat(v[None], cfg.num_seeds) for k, v in inputs.items()}
    template = jax.eval_shape(jax.vmap(loop.init_seed), seed_keys(seed_key(0), cfg.num_seeds), lanes)
    for attempt in range(READ_ATTEMPTS):
        step, path = checkpoint.latest(run_dir, what=f"run directory {run_dir}")
        meta = checkpoint.read_meta(path) or {}
        check_record(cfg, meta, path)
        try:
            restored = checkpoint.restore(path, template)
            break
        except checkpoint.CheckpointGone:
            if attempt == READ_ATTEMPTS - 1:
                raise
            # a run training in the directory rotated it away (keep_checkpoints) after it was chosen: the newest now
    agent_state = jax.tree.map(lambda x: jnp.asarray(x[seed]), restored.agent)
    agent = loop.agent_of(inputs)
    obs_dtype = np.dtype(jax.eval_shape(loop.env.reset, jax.random.PRNGKey(0), loop.env_params)[0].dtype)
    key = jax.random.PRNGKey(ACT_KEY)
    act = one_or_batch(lambda obs: agent.act(agent_state, obs, key, False), loop.env.spec.obs_shape, obs_dtype)
    return Policy(jax.jit(act), loop.env.spec, obs_dtype, cfg.env.name, cfg.algo.name, int(seed), step, path,
                  meta.get("config_sha256"))


def one_or_batch(act_one: Callable, obs_shape: tuple[int, ...], obs_dtype) -> Callable:
    """`act_one` (one observation -> one action) for one observation or, vmapped, a batch of them."""

    def act(obs):
        obs = jnp.asarray(obs, obs_dtype)
        if obs.shape == tuple(obs_shape):
            return act_one(obs)
        if obs.shape[1:] == tuple(obs_shape):
            return jax.vmap(act_one)(obs)
        raise ValueError(f"the policy takes one observation of shape {tuple(obs_shape)} or a batch of shape "
                         f"[B, {', '.join(map(str, obs_shape))}]; got {tuple(obs.shape)}.")

    return act
