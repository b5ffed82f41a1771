"""The agent interface the training loop calls (what it learns from is `possjax.types.Transition`).

An algorithm module exposes `make(spec, cfg) -> Agent`, where `cfg` is its typed config
(an instance of its `@possjax.hyper.config` class, built once from the `algo` config
group) and `spec` the env's `EnvSpec`. The returned
functions are pure and act on ONE seed (the loop vmaps them over seeds):

    state            = agent.init(key)
    action           = agent.act(state, obs, key, explore)      # obs unbatched; explore static
    state, metrics   = agent.update(state, batch, key)          # batch: possjax.types.Transition of [B, ...]
    state, metrics   = agent.plan(state, batch, key)            # optional, every `plan_every(cfg)` env steps
    metrics          = agent.diagnose(state, buffer, key, window) # optional, once per logged chunk
    state            = agent.episode_end(state)                  # optional, after an update whose env steps ended an episode
    state            = agent.new_episode(state, key)             # optional, after every env step that ended an episode
    mask             = agent.replay_mask(key)                    # optional, drawn for every transition stored

A module whose agent plans also exposes `plan_every(cfg) -> int`, the env steps between planning updates
(0: no planning update), a function of the config alone: the loop's schedule (`possjax.train.Schedule`)
is known before any agent is built.

`metrics` is a flat dict of float32 scalars or small vectors (e.g. one weight per
ensemble member); it must contain "loss", which the loop checks for NaN/inf.
`diagnose` reads (never changes) the agent and its replay buffer at the end of each
logged chunk, `window` being the chunk's env steps; its scalars join updates.csv.
Every module declares its typed config, `CONFIGS = {name: <@config class>}`
(`possjax.hyper`): each key's default, rule and doc, and whether it is traced.
The loop builds `cfg` from the run's config with every key (a missing one at its
default); its values were checked by those rules (`possjax.validation`), choices
included. `make`, `check` and `plan_every` start with `cfg = typed(CONFIGS, cfg)`,
which passes an instance through and turns a plain dict (a test's) into one.
A module may also expose `check(spec, cfg)` raising `ConfigError` for settings it
cannot run, `PairingError` where it cannot run on the env at all (e.g. a
discrete-action algorithm on a continuous env); the loop calls it before compiling
anything.

Numeric hyperparameters (the fields of the dataclass declared traced: rates,
discounts, widths, ...) are inputs of the compiled program, not constants baked into it: the
loop calls `make` inside its traced functions with those fields of `cfg` set to
traced scalars (`dataclasses.replace`), so one program serves every value and a sweep vmaps them. Read
them as `cfg.key` and use them only in jnp arithmetic: never `float()`, `int()`,
`if` or a shape. Whether a nullable one is null (`max_grad_norm: null`) is static.

Every module declares `READ_ONLY_WITH`, next to the code that reads them: the numeric
hyperparameters its config has that some choice of code path never reads, each with the
choices that do read it, `{key: {option: values}}` (read when ANY listed option has one of
its values; `SET` stands for any value but null; `{}`: never read). A key not listed is
read whenever it is set. `possjax.sweep` refuses a sweep over a key the config does not
read (every variant would be the same run); tests/test_sweep.py checks the declarations
against the traced functions.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax


SET = "<set>"  # in a READ_ONLY_WITH condition: the option has any value but null


class Agent(NamedTuple):
    init: Callable[[jax.Array], Any]
    act: Callable[..., jax.Array]
    update: Callable[..., tuple[Any, dict]]
    plan: Callable[..., tuple[Any, dict]] | None = None
    diagnose: Callable[..., dict] | None = None  # (state, buffer, key, window) -> metrics, once per chunk
    episode_end: Callable[[Any], Any] | None = None  # applied once per iteration in which an episode ended (None: never)
    # After every env step that ended an episode, warm-up included (e.g. Thompson sampling's next acting member).
    new_episode: Callable[[Any, jax.Array], Any] | None = None
    # key -> the bootstrap masks stored with each transition (`Transition.mask`; None: no masks).
    replay_mask: Callable[[jax.Array], jax.Array] | None = None
