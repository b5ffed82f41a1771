"""Tabular possibilistic atomic Q-learning (thesis Section 3.1, Appendix B).

For every (state, action) the agent keeps a possibility distribution p(q_j | s, a)
over N atoms q_1 = V_min < ... < q_N = V_max, initialised to ignorance (p = 1).

* act: the maximum expected value Q̄(s, a) = max_j q_j p(q_j | s, a) and
  a = argmax_a Q̄(s, a) (ties -> lowest index); ε-greedy on top when `explore`.
* update, per transition (s, a, r, s'): a* = argmax_a' Q̄(s', a'), targets
  T_k = r + γ q_k weighted by p(q_k | s', a*), Gaussian-kernel support with width
  σ, sup-normalised product with p(· | s, a), EMA floor with α
  (`possjax.possibility.atomic_bellman_update`). A batch is applied in order, one
  transition at a time, so duplicates of a pair are not lost; for the online
  algorithm of the thesis use a batch of the single latest transition
  (train_every = batch_size = buffer_size = learning_starts = 1).

States are read from one-hot observations (argmax). σ, α and ε live in the
agent state as float32 scalars, so a σ-sweep is a `vmap` over
`init_with(key, sigma=sigmas)` in one compile.

Config keys (`AtomicConfig`, from which `possjax/conf/algo/atomic.yaml` is generated): atoms, v_min, v_max, sigma,
alpha, epsilon, gamma, aggregate ("sum" as in the thesis, or "max"), sigma_scaling ("none", or
"count": the kernel width of an update of (s, a) is σ/√(1 + N(s, a)), N its earlier updates, so a
well-visited pair gets a tight distribution; Chapter 8's count-scaled variance).
"""

from __future__ import annotations

import functools
from typing import Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from possjax import possibility as poss
from possjax.agents.base import Agent
from possjax.types import PairingError, Transition
from possjax.hyper import config, hyper, typed
from possjax.rules import COUNT, FRACTION, POSITIVE, RATE, Choice, Integer, Real

SIGMA_SCALINGS = ("none", "count")


@config
class AtomicConfig:
    """Tabular possibilistic atomic Q-learning (thesis Section 3.1); needs a one-hot tabular env (env=two_state).
    The schedule is online tabular Q-learning through the replay loop: every update sees exactly the latest
    transition (train_every = batch_size = buffer_size = learning_starts = 1)."""

    name: ClassVar[str] = "atomic"
    atoms: int = hyper(51, Integer(2), doc="N atoms equally spaced in [v_min, v_max]")
    v_min: float = hyper(0.0, Real(), traced=True)
    v_max: float = hyper(5.0, Real(), traced=True, doc="above max Q* = 4 of two_state, so the optimistic top atom "
                                                       "is never the truth itself")
    sigma: float = hyper(3.0, RATE, traced=True, doc="Gaussian-kernel width σ; on two_state σ <= 1 (and σ = 100) "
                                                     "are trapped, see tests/test_atomic.py")
    alpha: float = hyper(0.9, Real(0.0, 1.0, high_open=True), traced=True,
                         doc="EMA floor: a possibility never drops below α times its old value (Section 3.1.2)")
    epsilon: float = hyper(0.0, FRACTION, traced=True, doc="ε-greedy on top of max-expected-value action "
                                                           "selection; 0 = the greedy policy of Figure B.5")
    aggregate: str = hyper("sum", Choice(("sum", "max")), doc="support of a source atom over target atoms: "
                                                              "\"sum\" (thesis) or \"max\" (maxitive variant)")
    gamma: float = hyper(0.5, FRACTION, traced=True, doc="Figure B.4")
    train_every: int = hyper(1, POSITIVE, doc="env steps per update")
    batch_size: int = hyper(1, POSITIVE)
    buffer_size: int = hyper(1, POSITIVE)
    learning_starts: int = hyper(1, COUNT)
    sigma_scaling: str = hyper("none", Choice(SIGMA_SCALINGS), doc="none; count: kernel width σ/√(1 + N(s,a)) for "
                                                                   "a pair updated N times before")


CONFIGS = {"atomic": AtomicConfig}

# σ, α, ε, γ, v_min and v_max are read under every choice (see possjax.agents.base).
READ_ONLY_WITH = {}


def count_scaled_sigma(sigma, n):
    """Kernel width σ / √(1 + N(s, a)) of `sigma_scaling=count`: the standard error of a mean of N draws of
    spread σ, so a well-visited pair's targets support only atoms close to them (tight distributions)."""
    return sigma / jnp.sqrt(1.0 + n)


class AtomicState(NamedTuple):
    p: jax.Array  # [S, A, N] possibility of each atom per (state, action)
    sigma: jax.Array  # () Gaussian kernel width
    alpha: jax.Array  # () EMA floor factor
    epsilon: jax.Array  # () ε of ε-greedy when explore=True
    updates: jax.Array  # () int32, transitions learnt from
    counts: jax.Array | None = None  # [S, A] visits N(s, a) learnt from, with sigma_scaling=count (else None)


def check(spec, cfg) -> None:
    """Raise PairingError unless the env is discrete with one-hot observations (ranges: possjax.validation)."""
    cfg = typed(CONFIGS, cfg)
    if not spec.discrete:
        raise PairingError(f"atomic needs a discrete-action env; {spec.name} is {spec.describe_actions()}.")
    if spec.one_hot_size is not None:  # the env gives the state's index itself
        return
    if len(spec.obs_shape) != 1 or spec.obs_shape[0] < 1:
        raise PairingError(f"atomic needs one-hot observations of shape (num_states,); {spec.name} has "
                           f"{spec.obs_shape}.")
    _check_one_hot(spec)


def _check_one_hot(spec) -> None:
    """Probe the registered env: its reset observation must be a float one-hot vector."""
    from possjax import envs

    try:
        env, params = envs.make(spec.name)
    except ValueError:  # not registered (e.g. a wrapped or ad-hoc env): trust the shape check
        return
    obs, _ = env.reset(jax.random.PRNGKey(0), params)
    obs = np.asarray(obs)
    one_hot = obs.shape == tuple(spec.obs_shape) and np.all((obs == 0) | (obs == 1)) and obs.sum() == 1
    if not one_hot:
        raise PairingError(f"atomic is tabular and needs one-hot observations; {spec.name}'s are not.")


class AtomicParts(NamedTuple):
    """`make`'s agent plus the pieces tests and σ-sweeps use."""

    agent: Agent
    init_with: Callable[..., AtomicState]  # init_with(key, sigma=, alpha=, epsilon=): vmappable over them
    q_bar: Callable[[AtomicState], jax.Array]  # [S, A] maximum expected values
    atoms: jax.Array  # [N]


def make(spec, cfg) -> Agent:
    """The Agent the training loop calls (see `possjax.agents.base`)."""
    return build(spec, cfg).agent


def state_index(obs) -> jax.Array:
    """The state of a one-hot observation: the index of its 1 (argmax), or the index itself where the env gives
    it (`EnvSpec.one_hot_size`; -1, the all-zero vector, is state 0 as argmax reads it)."""
    if jnp.issubdtype(jnp.asarray(obs).dtype, jnp.integer):
        return jnp.clip(obs, 0).astype(jnp.int32)
    return jnp.argmax(obs)


def epsilon_greedy_act(atoms, num_actions, state: AtomicState, obs, key, explore=False):
    """The max-expected-value action in the one-hot state `obs`; with `explore`, a uniform one with probability ε."""
    s = state_index(obs)
    greedy = jnp.argmax(poss.atomic_mev(atoms, state.p[s])).astype(jnp.int32)
    if not explore:
        return greedy
    k_eps, k_act = jax.random.split(key)
    rand = jax.random.randint(k_act, (), 0, num_actions, jnp.int32)
    return jnp.where(jax.random.uniform(k_eps) < state.epsilon, rand, greedy)


def learn_transition(atoms, gamma, aggregate, p, tr: Transition, sigma, alpha, counts=None):
    """The atomic Bellman update of π(s, a) from one transition (Section 3.1): (new table, its largest change)."""
    s, s_next = state_index(tr.obs), state_index(tr.next_obs)
    a = jnp.asarray(tr.action, jnp.int32).reshape(())
    if counts is not None:  # the width for this pair from its visits so far (σ itself on the first)
        sigma = count_scaled_sigma(sigma, counts[s, a])
    a_star = jnp.argmax(poss.atomic_mev(atoms, p[s_next]))
    reward = jnp.asarray(tr.reward, jnp.float32).reshape(())
    discount = gamma * (1.0 - jnp.asarray(tr.terminated, jnp.float32).reshape(()))  # bootstrap on truncation
    new = poss.atomic_bellman_update(p[s, a], p[s_next, a_star], atoms, reward, discount, sigma, alpha, aggregate)
    return p.at[s, a].set(new), jnp.max(jnp.abs(new - p[s, a]))


def build(spec, cfg) -> AtomicParts:
    """Agent functions closed over the static config (atoms, γ); σ, α, ε come from the state."""
    cfg = typed(CONFIGS, cfg)
    num_states, num_actions, n = spec.obs_size, spec.num_actions, int(cfg.atoms)
    atoms = poss.uniform_atoms(cfg.v_min, cfg.v_max, n)
    gamma = cfg.gamma
    aggregate = cfg.aggregate
    count_sigma = cfg.sigma_scaling == "count"

    def init_with(key, sigma=cfg.sigma, alpha=cfg.alpha, epsilon=cfg.epsilon):
        del key  # ignorance prior: deterministic
        return AtomicState(
            p=jnp.ones((num_states, num_actions, n), jnp.float32),
            sigma=jnp.asarray(sigma, jnp.float32),
            alpha=jnp.asarray(alpha, jnp.float32),
            epsilon=jnp.asarray(epsilon, jnp.float32),
            updates=jnp.zeros((), jnp.int32),
            counts=jnp.zeros((num_states, num_actions), jnp.float32) if count_sigma else None,
        )

    def init(key):
        return init_with(key)

    def q_bar(state):
        """[S, A] maximum expected values."""
        return poss.atomic_mev(atoms, state.p)

    act = functools.partial(epsilon_greedy_act, atoms, num_actions)
    learn_one = functools.partial(learn_transition, atoms, gamma, aggregate)

    def update(state, batch: Transition, key):
        del key

        if count_sigma:
            def body(carry, tr):
                p, counts = carry
                p, delta = learn_one(p, tr, state.sigma, state.alpha, counts)
                s, a = state_index(tr.obs), jnp.asarray(tr.action, jnp.int32).reshape(())
                return (p, counts.at[s, a].add(1.0)), delta

            (p, counts), deltas = jax.lax.scan(body, (state.p, state.counts), batch)
            state = state._replace(counts=counts)
        else:
            def body(p, tr):
                return learn_one(p, tr, state.sigma, state.alpha)

            p, deltas = jax.lax.scan(body, state.p, batch)
        state = state._replace(p=p, updates=state.updates + deltas.shape[0])
        qb = q_bar(state)
        metrics = {
            "loss": jnp.max(deltas).astype(jnp.float32),
            "greedy_mev": jnp.max(qb, axis=-1).astype(jnp.float32),  # [S]
            "greedy_action": jnp.argmax(qb, axis=-1).astype(jnp.float32),  # [S]
        }
        return state, metrics

    return AtomicParts(Agent(init=init, act=act, update=update), init_with, q_bar, atoms)
