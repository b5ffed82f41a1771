"""Fidelity of our pure-JAX LunarLander against Gymnasium's LunarLander-v3 (Box2D).

Run with `pytest -s tests/test_lunar_lander.py` to see both sides' numbers.
Our episodes run vmapped in jitted scans of CHUNK steps (one compile per env class,
shared through module fixtures); Gymnasium's run in a plain Python loop.
"""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.box2d.lunar_lander import heuristic as gym_heuristic

from possjax import envs
from possjax.envs import lunar_lander as ll

CHUNK = 100
MAX_STEPS = 1000
# 200 heuristic episodes a side, not 50: over 50 episodes Gymnasium itself ranges from
# 92 % to 98 % landings and 241 to 265 mean return depending on the seeds.
N_HEURISTIC = 200
N_RANDOM = 200
HEURISTIC, RANDOM = 0, 1


def _make_chunk(env, params):
    """jit(vmap(scan)): CHUNK steps of every env copy; records per-step outputs."""

    def one(carry, key, policy):
        obs, state, done = carry

        def body(c, k):
            obs, state, done = c
            k_act, k_step = jax.random.split(k)
            act = jnp.where(policy == HEURISTIC, ll.heuristic(obs), jax.random.randint(k_act, (), 0, 4))
            obs2, state2, r, term, trunc, info = env.step(k_step, state, act, params)
            out = dict(alive=~done, reward=r, term=term, trunc=trunc, obs=info["final_obs"], action=act)
            return (obs2, state2, done | term | trunc), out

        return jax.lax.scan(body, (obs, state, done), jax.random.split(key, CHUNK))

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


def _reset(env, params, keys):
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    return obs, state, jnp.zeros(keys.shape[0], jnp.bool_)


def _episodes(chunk, env, params, seed, n, policy):
    """First episode of each of n copies; returns dict of per-episode numpy stats."""
    key = jax.random.PRNGKey(seed)
    k_reset, key = jax.random.split(key)
    carry = _reset(env, params, jax.random.split(k_reset, n))
    ret, length, last = np.zeros(n), np.zeros(n, int), np.zeros(n)
    for _ in range(MAX_STEPS // CHUNK):
        key, k = jax.random.split(key)
        carry, out = chunk(carry, jax.random.split(k, n), policy)
        out = jax.device_get(out)
        alive = out["alive"]
        ret += (out["reward"] * alive).sum(1)
        length += alive.sum(1)
        ended = alive & (out["term"] | out["trunc"])
        for i, t in zip(*np.nonzero(ended)):
            last[i] = out["reward"][i, t]
        if bool(np.all(jax.device_get(carry[2]))):
            break
    return dict(ret=ret, len=length, last=last, carry=carry)


def _gym_episodes(n, policy, seed):
    env = gym.make("LunarLander-v3")
    rng = np.random.default_rng(seed)
    ret, length, last = [], [], []
    for ep in range(n):
        s, _ = env.reset(seed=seed + ep)
        total, steps = 0.0, 0
        while True:
            a = gym_heuristic(env, s) if policy == HEURISTIC else int(rng.integers(4))
            s, r, term, trunc, _ = env.step(a)
            total += r
            steps += 1
            if term or trunc:
                break
        ret.append(total)
        length.append(steps)
        last.append(r)
    env.close()
    return dict(ret=np.array(ret), len=np.array(length), last=np.array(last))


@pytest.fixture(scope="module")
def dense():
    env, params = envs.make("lunar_lander")
    return env, params, _make_chunk(env, params)


@pytest.fixture(scope="module")
def ours_heuristic(dense):
    env, params, chunk = dense
    return _episodes(chunk, env, params, seed=0, n=N_HEURISTIC, policy=HEURISTIC)


@pytest.fixture(scope="module")
def ours_random(dense):
    env, params, chunk = dense
    return _episodes(chunk, env, params, seed=1, n=N_RANDOM, policy=RANDOM)


def _summary(name, d):
    landed = np.mean(d["last"] == 100.0)
    print(
        f"  {name:<28s} mean return {d['ret'].mean():8.2f}  mean length {d['len'].mean():7.1f}  "
        f"landed {landed:5.0%}  crashed/out {np.mean(d['last'] == -100.0):5.0%}"
    )
    return landed


def test_heuristic_port_matches_gymnasium():
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1.5, 1.5, size=(2000, 8)).astype(np.float32)
    obs[:, 6:] = rng.integers(0, 2, size=(2000, 2))
    env = gym.make("LunarLander-v3")
    theirs = np.array([gym_heuristic(env, o) for o in obs])
    ours = np.asarray(jax.jit(jax.vmap(ll.heuristic))(jnp.asarray(obs)))
    agree = np.mean(theirs == ours)
    print(f"\n  heuristic port agreement on 2000 random observations: {agree:.2%}")
    assert agree >= 0.995


def test_heuristic_lands_like_gymnasium(ours_heuristic):
    theirs = _gym_episodes(N_HEURISTIC, HEURISTIC, seed=0)
    print(f"\nHeuristic controller, {N_HEURISTIC} episodes each:")
    landed = _summary("ours (pure JAX)", ours_heuristic)
    _summary("Gymnasium LunarLander-v3", theirs)
    their_landed = np.mean(theirs["last"] == 100.0)
    # The brief's bar, >= 90 %, on 200 episodes rather than 50: a rate near 90 % has a standard
    # error of ~4 points on 50 episodes (Gymnasium's own 93 % would fail a 50-episode check about
    # one time in seven), ~2 points on 200. Measured: ours 90.5 % (seed 0), Gymnasium 93 %.
    assert landed >= 0.9, f"ours landed {landed:.1%} (Gymnasium {their_landed:.1%})"
    ours_mean, their_mean = ours_heuristic["ret"].mean(), theirs["ret"].mean()
    assert abs(ours_mean - their_mean) <= 0.15 * abs(their_mean)


def test_random_actions_like_gymnasium(ours_random):
    theirs = _gym_episodes(N_RANDOM, RANDOM, seed=1000)
    print(f"\nUniformly random actions, {N_RANDOM} episodes each:")
    _summary("ours (pure JAX)", ours_random)
    _summary("Gymnasium LunarLander-v3", theirs)
    for stat in ("ret", "len"):
        ours_m, their_m = ours_random[stat].mean(), theirs[stat].mean()
        assert abs(ours_m - their_m) <= 0.2 * abs(their_m), stat


def test_first_step_closed_form_matches_solver():
    """The reset-time step is done in closed form; the full solver agrees."""
    ground = jnp.full((ll.CHUNKS,), ll.HELIPAD_Y, jnp.float32)
    solver = jax.jit(ll._solver_first_step)
    for push in [(1000.0, -1000.0), (-600.0, 300.0), (0.0, 0.0)]:
        a = ll._first_step(jnp.array(push), ground, -10.0)
        b = solver(jnp.array(push), ground, -10.0)
        np.testing.assert_allclose(ll._observe(a), ll._observe(b), atol=2e-3)


def test_sparse_rewards_follow_definition(dense):
    env_d, params, chunk_d = dense
    env_s, params_s = envs.make("sparse_lunar_lander")
    chunk_s = _make_chunk(env_s, params_s)
    n = 64
    keys_reset = jax.random.split(jax.random.PRNGKey(7), n)
    keys = jax.random.split(jax.random.PRNGKey(8), n)
    _, out_s = chunk_s(_reset(env_s, params_s, keys_reset), keys, RANDOM)
    _, out_d = chunk_d(_reset(env_d, params, keys_reset), keys, RANDOM)
    out_s, out_d = jax.device_get(out_s), jax.device_get(out_d)
    # same dynamics
    np.testing.assert_array_equal(out_s["obs"], out_d["obs"])
    np.testing.assert_array_equal(out_s["term"], out_d["term"])
    o = out_s["obs"]
    expected = -0.04 * np.sqrt(o[..., 0] ** 2 + o[..., 1] ** 2) - 0.02 * (np.abs(o[..., 2]) + np.abs(o[..., 3]))
    rested = out_d["reward"] == 100.0
    expected = np.where(out_s["term"], np.where(rested, 1.0, -1.0), expected)
    np.testing.assert_allclose(out_s["reward"], expected, rtol=1e-5, atol=1e-6)
    print(
        f"\n  sparse: {out_s['term'].sum()} terminations over {n}x{CHUNK} steps, "
        f"mean step reward {out_s['reward'].mean():.4f}; rewards match the definition"
    )
    assert out_s["term"].sum() > 0


def test_render_smoke(dense, ours_random, tmp_path):
    env, params, _ = dense
    carry = ours_random["carry"]
    state = jax.tree.map(lambda x: x[0], carry[1])
    frame = env.render(state, params)
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert frame.std() > 10
    from possjax.envs.render import render_cartpole, save_gif

    cp = render_cartpole(0.3, 0.1)
    assert cp.shape == (400, 600, 3) and cp.dtype == np.uint8 and cp.std() > 5
    path = save_gif([frame, cp], str(tmp_path / "smoke.gif"), fps=10)
    assert (tmp_path / "smoke.gif").stat().st_size > 0 and path.endswith(".gif")
