"""Tabular possibilistic atomic Q-learning on the two-state MDP (thesis Section 3.1, Appendix B).

`python tests/test_atomic.py` prints the σ-sweep table with more seeds.
"""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from possjax import conf as possjax_conf, envs
from possjax.envs import two_state
from possjax.envs.core import EnvSpec
from possjax import possibility as poss
from possjax.types import ConfigError, Transition
from possjax.agents import atomic
from possjax.hyper import as_dict

CONF = pathlib.Path(possjax_conf.DIR)  # the library's config defaults


def _cfg(**overrides):
    return as_dict(atomic.AtomicConfig, **overrides)


# ------------------------------------------------------------------------- the MDP


def test_q_star_by_value_iteration_matches_closed_form():
    P, R = two_state.tables()
    np.testing.assert_allclose(P.sum(-1), 1.0)
    Q = two_state.value_iteration(P, R, two_state.GAMMA)
    g = two_state.GAMMA
    v1 = 2.0 / (1 - g)  # stay in s1 forever
    v0 = g * (v1 / 2) / (1 - g / 2)  # V0 = γ(V1 + V0)/2
    expect = np.array([[0.5 + g * v0, g * (v1 + v0) / 2], [2.0 + g * v1, g * v0]])
    np.testing.assert_allclose(Q, expect, atol=1e-9)
    np.testing.assert_allclose(Q, [[7 / 6, 4 / 3], [4.0, 2 / 3]], atol=1e-9)
    np.testing.assert_array_equal(Q.argmax(1), [1, 0])  # a1 ("switch") in s0, a0 ("stay") in s1
    # The trap is a fixed point of greedy play: under "always a0", Q(s0, a0) = 1 and the
    # learner only escapes if its estimate of Q(s0, a1) (true 1.25 under that policy) stays above 1.


def test_env_matches_tables():
    env, params = envs.make("two_state")
    assert env.spec.obs_shape == (2,) and env.spec.num_actions == 2 and env.spec.discrete
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    np.testing.assert_array_equal(obs, [1.0, 0.0])
    assert obs.dtype == jnp.float32
    P, R = two_state.tables()
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)

    @jax.jit
    def one(s, a):
        st = state._replace(env_state=jnp.int32(s))
        obs, _, r, term, trunc, info = jax.vmap(env.step, (0, None, None, None))(keys, st, a, params)
        return info["final_obs"], r, term

    for s in range(2):
        for a in range(2):
            nxt, r, term = one(s, a)
            np.testing.assert_allclose(np.asarray(nxt).mean(0), P[s, a], atol=0.03)
            np.testing.assert_allclose(r, R[s, a])
            assert not np.any(np.asarray(term))


def test_env_truncates_and_resets_to_start():
    env, params = envs.make("two_state")
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    step = jax.jit(env.step)
    key = jax.random.PRNGKey(2)
    for t in range(env.spec.max_episode_steps):
        key, k = jax.random.split(key)
        obs, state, r, term, trunc, info = step(k, state, jnp.int32(1), params)
        assert bool(trunc) == (t == env.spec.max_episode_steps - 1)
    np.testing.assert_array_equal(obs, [1.0, 0.0])


# -------------------------------------------------------------------------- config


def test_check_accepts_configs_and_rejects_bad_ones():
    env, _ = envs.make("two_state")
    cfg = _cfg()
    assert cfg["name"] == "atomic" and cfg["gamma"] == 0.5
    for key in ("train_every", "batch_size", "buffer_size", "learning_starts"):
        assert cfg[key] == 1
    assert yaml.safe_load((CONF / "env" / "two_state.yaml").read_text())["name"] == "two_state"
    atomic.check(env.spec, cfg)
    continuous = EnvSpec(name="pendulum", obs_shape=(3,), max_episode_steps=200, action_low=(-2.0,), action_high=(2.0,))
    with pytest.raises(ConfigError, match="discrete"):
        atomic.check(continuous, cfg)
    image = EnvSpec(name="pixels", obs_shape=(8, 8), max_episode_steps=10, num_actions=2)
    with pytest.raises(ConfigError, match="one-hot"):
        atomic.check(image, cfg)


def test_check_rejects_non_one_hot_registered_env():
    pytest.importorskip("gymnax")
    env, _ = envs.make("cartpole")  # discrete, 1-D obs, but not one-hot
    with pytest.raises(ConfigError, match="one-hot"):
        atomic.check(env.spec, _cfg())


# ------------------------------------------------------------------ the update


def test_atomic_update_hand_computed():
    """Atoms {0, 1}, r = 0.5, γ = 0.5, σ = 1, α = 0.9, p(·|s',a*) = (1, 0.5).

    Targets T = (0.5, 1.0); support ℓ_0 = e^{-1/8} + 0.5 e^{-1/2} = 1.185762,
    ℓ_1 = e^{-1/8} + 0.5 = 1.382497.
    * p(·|s,a) = (1, 1):   ℓ·p / max = (0.857696, 1); EMA floor 0.9·1 binds -> (0.9, 1).
    * p(·|s,a) = (1, 0.5): ℓ·p / max = (1, 0.582957); floor 0.45 does not bind.
    * terminal: all targets = r = 0.5, so ℓ ∝ (e^{-1/8}, e^{-1/8}) and p is unchanged.
    """
    atoms = jnp.array([0.0, 1.0])
    p_next = jnp.array([1.0, 0.5])
    upd = jax.jit(lambda p_sa, discount: poss.atomic_bellman_update(p_sa, p_next, atoms, 0.5, discount, 1.0, 0.9))
    np.testing.assert_allclose(upd(jnp.array([1.0, 1.0]), 0.5), [0.9, 1.0], rtol=1e-5)
    np.testing.assert_allclose(upd(jnp.array([1.0, 0.5]), 0.5), [1.0, 0.582957], rtol=1e-5)
    np.testing.assert_allclose(upd(jnp.array([1.0, 0.5]), 0.0), [1.0, 0.5], rtol=1e-5)
    support = jax.jit(poss.atomic_log_support)(atoms, p_next, 0.5, 0.5, 1.0)
    np.testing.assert_allclose(np.exp(support), [1.185762, 1.382497], rtol=1e-5)


def test_agent_update_and_act_hand_computed():
    """Same numbers through the agent: a* is picked by max expected value, only (s, a) changes."""
    env, _ = envs.make("two_state")
    parts = atomic.build(env.spec, _cfg(atoms=2, v_min=0.0, v_max=1.0, sigma=1.0, alpha=0.9, epsilon=0.0))
    state = parts.init_with(jax.random.PRNGKey(0))
    # s1: Q̄(s1, a0) = max(0·1, 1·0.5) = 0.5 > Q̄(s1, a1) = 0.2, so a* = a0 and p_next = (1, 0.5)
    p = np.ones((2, 2, 2), np.float32)
    p[1, 0], p[1, 1], p[0, 1] = [1.0, 0.5], [1.0, 0.2], [1.0, 0.5]
    state = state._replace(p=jnp.asarray(p))
    one_hot = lambda s: jax.nn.one_hot(s, 2, dtype=jnp.float32)  # noqa: E731
    batch = Transition(
        obs=one_hot(jnp.array([0])), action=jnp.array([1]), reward=jnp.array([0.5]),
        next_obs=one_hot(jnp.array([1])), terminated=jnp.array([False]), truncated=jnp.array([False]),
    )
    new, metrics = jax.jit(parts.agent.update)(state, batch, jax.random.PRNGKey(1))
    np.testing.assert_allclose(new.p[0, 1], [1.0, 0.582957], rtol=1e-5)
    np.testing.assert_array_equal(np.delete(np.asarray(new.p).reshape(4, 2), 1, axis=0),
                                  np.delete(np.asarray(p).reshape(4, 2), 1, axis=0))
    np.testing.assert_allclose(metrics["loss"], 0.082957, rtol=1e-4)
    np.testing.assert_allclose(metrics["greedy_mev"], [1.0, 0.5], rtol=1e-6)  # s0: a0 is still ignorant
    np.testing.assert_array_equal(metrics["greedy_action"], [0.0, 0.0])
    assert int(new.updates) == 1
    # act: greedy by maximum expected value (ignorance ties break to action 0); ε = 1: uniform
    greedy = jax.jit(jax.vmap(lambda s: parts.agent.act(new, one_hot(s), jax.random.PRNGKey(2), False)))
    np.testing.assert_array_equal(greedy(jnp.arange(2)), [0, 0])
    ones = parts.init_with(jax.random.PRNGKey(0), epsilon=1.0)
    explore = jax.jit(jax.vmap(lambda k: parts.agent.act(ones, one_hot(0), k, True)))
    assert 0.35 < float(jnp.mean(explore(jax.random.split(jax.random.PRNGKey(3), 400)))) < 0.65


# ------------------------------------------------------------------- σ sweep

SWEEP_SIGMAS = (0.1, 0.3, 1.0, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)


def sigma_sweep(sigmas=SWEEP_SIGMAS, seeds=4, steps=10_000, **cfg):
    """Online greedy max-expected-value learning on two_state, vmapped over σ × seeds in one compile.

    Returns dict of arrays [len(sigmas), seeds, ...]: final greedy action per state,
    final Q̄ [S, A], and the fraction of s0-decisions that chose a1 over the last quarter.
    """
    env, params = envs.make("two_state")
    parts = atomic.build(env.spec, _cfg(**cfg))
    agent = parts.agent

    def run(sigma, key):
        k_reset, k_loop = jax.random.split(key)
        obs, env_state = env.reset(k_reset, params)
        state = parts.init_with(k_reset, sigma=sigma)

        def step(carry, key):
            state, obs, env_state = carry
            k_act, k_env, k_upd = jax.random.split(key, 3)
            action = agent.act(state, obs, k_act, True)
            next_obs, env_state, reward, term, trunc, info = env.step(k_env, env_state, action, params)
            batch = jax.tree.map(lambda x: x[None], Transition(obs, action, reward, info["final_obs"], term, trunc))
            state, metrics = agent.update(state, batch, k_upd)
            at_start = obs[0] == 1.0
            return (state, next_obs, env_state), (at_start, at_start & (action == 1), metrics["loss"])

        (state, _, _), (at_start, chose_a1, loss) = jax.lax.scan(
            step, (state, obs, env_state), jax.random.split(k_loop, steps)
        )
        tail = slice(3 * steps // 4, None)
        frac_a1 = jnp.sum(chose_a1[tail]) / jnp.maximum(jnp.sum(at_start[tail]), 1)
        q_bar = parts.q_bar(state)
        return {"greedy": jnp.argmax(q_bar, -1), "q_bar": q_bar, "frac_a1": frac_a1, "loss_finite": jnp.all(jnp.isfinite(loss))}

    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    fn = jax.jit(jax.vmap(jax.vmap(run, (None, 0)), (0, None)))
    return jax.tree.map(np.asarray, fn(jnp.asarray(sigmas, jnp.float32), keys))


def format_table(sigmas, out):
    optimal = np.array([1, 0])
    lines = ["| σ | greedy optimal in s0 (seeds) | in s1 | a1 share of s0 steps, last 25% | mean Q̄(s0,a0), Q̄(s0,a1) |",
             "|---|---|---|---|---|"]
    for i, s in enumerate(sigmas):
        g = out["greedy"][i]
        qb = out["q_bar"][i].mean(0)
        lines.append(f"| {s:g} | {np.mean(g[:, 0] == optimal[0]):.2f} | {np.mean(g[:, 1] == optimal[1]):.2f} | "
                     f"{out['frac_a1'][i].mean():.2f} | {qb[0, 0]:.2f}, {qb[0, 1]:.2f} |")
    return "\n".join(lines)


def test_sigma_sweep_greedy_mev_policy():
    """Small σ: a single unlucky bridge transition collapses p(·|s0,a1) -> trapped on a0.
    Moderate σ: converges to the optimal a1. Huge σ: the kernel is flat, evidence barely
    moves p, and the ignorance tie-break (a0) keeps the trap."""
    out = sigma_sweep()
    print("\n" + format_table(SWEEP_SIGMAS, out))
    assert np.all(out["loss_finite"])
    idx = {s: i for i, s in enumerate(SWEEP_SIGMAS)}
    for s in (3.0, 5.0, 10.0):  # converge: optimal greedy policy in both states, every seed
        np.testing.assert_array_equal(out["greedy"][idx[s]], np.tile([1, 0], (out["greedy"].shape[1], 1)))
        assert np.all(out["frac_a1"][idx[s]] > (0.95 if s < 10 else 0.8))
    for s in (0.1, 0.3):  # trapped in s0, still right in s1
        np.testing.assert_array_equal(out["greedy"][idx[s]][:, 0], 0)
        np.testing.assert_array_equal(out["greedy"][idx[s]][:, 1], 0)
        assert np.all(out["frac_a1"][idx[s]] < 0.1)
    np.testing.assert_array_equal(out["greedy"][idx[100.0]][:, 0], 0)  # flat kernel: tie-break trap
    assert np.all(out["frac_a1"][idx[100.0]] < 0.5)


if __name__ == "__main__":
    sigmas = (0.03, 0.1, 0.3, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)
    print(format_table(sigmas, sigma_sweep(sigmas, seeds=16)))
