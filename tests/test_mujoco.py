"""Fidelity of the MJX Hopper / Walker2d / HalfCheetah against Gymnasium's v5 envs.

One jitted, vmapped rollout (lax.scan of the public `env.step`, auto-reset included)
per env, compiled once and shared by every test of the module; the sparse variant
differs only in its params (reward weights), so it reuses the same compiled rollout.

Gymnasium (MuJoCo C, float64) is driven from the same initial qpos/qvel and the same
actions; whenever our episode ends, Gymnasium is reset and set to our auto-reset
state, so the comparison runs across episodes. Tolerances: our physics runs in
float32; float32 round-off alone makes MJX differ from MuJoCo C by up to ~1e-5
(Hopper) and a few 1e-4 on Walker2d's larger joint velocities (with JAX x64 the same
MJX settings match MuJoCo C to ~1e-13, see envs/mujoco.py).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax.envs.core import TimeLimitState
from possjax.envs.mujoco import SPARSE_HOPPER_PARAMS, SPARSE_WALKER2D_PARAMS

T = 80  # steps per rollout
N = 4  # rollouts (seeds) per env, vmapped
SEED = 0
# Seed 0 starts 5 steps before the time limit, so truncation + auto-reset is exercised.
START_TIME = np.array([995, 0, 0, 0], np.int32)
# Bound on |our obs - Gymnasium's| per component x (Gymnasium's value): atol + rtol * max(1, |x|).
# Hopper: absolute 1e-4 (measured ~2e-5). Walker2d: relative, 2e-4 * max(1, |x|) (measured 1.6e-4: float32
# round-off amplified through its contacts; joint velocities reach ~30, so an absolute bound would be loose
# for small components and tight for large ones; with JAX x64 the same physics matches to ~1e-12).
OBS_BOUND = {"hopper": (1e-4, 0.0), "walker2d": (0.0, 2e-4)}


def _obs_bound(name, x):
    atol, rtol = OBS_BOUND[name]
    return atol + rtol * np.maximum(1.0, np.abs(x))


REW_ATOL = 5e-4

GYM_IDS = {"hopper": "Hopper-v5", "walker2d": "Walker2d-v5"}


def _make_rollout(env):
    def rollout(key, qpos, qvel, time0, actions, params):
        state = TimeLimitState(env.state_from(qpos, qvel), time0)
        keys = jax.random.split(key, actions.shape[0])

        def body(state, xs):
            k, a = xs
            obs, state, reward, terminated, truncated, info = env.step(k, state, a, params)
            out = dict(
                obs=obs,
                final_obs=info["final_obs"],
                reward=reward,
                terminated=terminated,
                truncated=truncated,
                qpos=state.env_state.qpos,
                qvel=state.env_state.qvel,
            )
            return state, out

        _, out = jax.lax.scan(body, state, (keys, actions))
        return out

    return jax.jit(jax.vmap(rollout, in_axes=(0, 0, 0, 0, 0, None)))


def _gym_rollout(gym_id, qpos0, qvel0, time0, actions, ours):
    """Step Gymnasium with our actions; on our episode ends, reset it to our reset state."""
    genv = gym.make(gym_id).unwrapped
    genv.reset(seed=SEED)
    genv.set_state(np.float64(qpos0), np.float64(qvel0))
    obs0 = genv._get_obs()
    res = dict(obs=[], reward=[], terminated=[], forward=[], survive=[], truncated=[])
    t = int(time0)
    for i, a in enumerate(actions):
        o, r, term, _, info = genv.step(np.float64(a))
        t += 1
        trunc = (t >= 1000) and not term
        for k, v in (("obs", o), ("reward", r), ("terminated", term), ("truncated", trunc)):
            res[k].append(v)
        res["forward"].append(info["reward_forward"])
        res["survive"].append(info.get("reward_survive", 0.0))  # HalfCheetah has no survive reward
        if term or trunc:
            genv.reset(seed=SEED + i + 1)
            genv.set_state(np.float64(ours["qpos"][i]), np.float64(ours["qvel"][i]))
            t = 0
    genv.close()
    return obs0, {k: np.asarray(v) for k, v in res.items()}


@pytest.fixture(scope="module", params=["hopper", "walker2d"])
def case(request):
    name = request.param
    env, params = envs.make(name)
    sparse, sparse_params = envs.make("sparse_" + name)
    rng = np.random.default_rng(SEED)
    nq, nv, nu = env.mj_model.nq, env.mj_model.nv, env.mj_model.nu
    # Gymnasium v5's reset distribution, in float32 (what our state holds).
    qpos = (env.mj_model.qpos0 + rng.uniform(-5e-3, 5e-3, (N, nq))).astype(np.float32)
    qvel = rng.uniform(-5e-3, 5e-3, (N, nv)).astype(np.float32)
    actions = rng.uniform(-1.0, 1.0, (N, T, nu)).astype(np.float32)  # full-range: falls
    keys = jax.random.split(jax.random.PRNGKey(SEED), N)
    rollout = _make_rollout(env)
    ours = jax.device_get(rollout(keys, qpos, qvel, START_TIME, actions, params))
    ours_sparse = jax.device_get(rollout(keys, qpos, qvel, START_TIME, actions, sparse_params))
    refs = [
        _gym_rollout(GYM_IDS[name], qpos[j], qvel[j], START_TIME[j], actions[j], {k: v[j] for k, v in ours.items()})
        for j in range(N)
    ]
    return dict(
        name=name, env=env, sparse=sparse, qpos=qpos, qvel=qvel, ours=ours, ours_sparse=ours_sparse, refs=refs
    )


def test_specs_and_sparse_envs():
    for name, obs_dim, act_dim in (("hopper", 11, 3), ("walker2d", 17, 6)):
        env, params = envs.make(name)
        sparse, sparse_params = envs.make("sparse_" + name)
        for e in (env, sparse):
            assert e.spec.obs_shape == (obs_dim,)
            assert e.spec.action_dim == act_dim and not e.spec.discrete
            assert e.spec.action_low == (-1.0,) * act_dim and e.spec.action_high == (1.0,) * act_dim
            assert e.spec.max_episode_steps == 1000
            assert e.dt == pytest.approx(0.008)
        # Same dynamics and termination; only the reward weights (params) differ.
        assert type(sparse) is type(env)
        assert sparse.spec == dataclasses.replace(env.spec, name="sparse_" + name)
        assert sparse.mj_model.opt.iterations == env.mj_model.opt.iterations
        assert (params.forward_reward_weight, params.healthy_reward, params.ctrl_cost_weight) == (1.0, 1.0, 1e-3)
    assert envs.make("sparse_hopper")[1] == SPARSE_HOPPER_PARAMS
    assert envs.make("sparse_walker2d")[1] == SPARSE_WALKER2D_PARAMS


def test_reset_distribution():
    env, params = envs.make("walker2d")
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(jax.random.PRNGKey(1), 64), params)
    assert obs.dtype == jnp.float32 and obs.shape == (64, 17)
    qpos0 = env.mj_model.qpos0.astype(np.float32)
    assert np.all(np.abs(np.asarray(state.env_state.qpos) - qpos0) <= 5e-3 + 1e-7)
    assert np.all(np.abs(np.asarray(state.env_state.qvel)) <= 5e-3)
    assert np.all(np.asarray(state.time) == 0)
    np.testing.assert_array_equal(obs[:, :8], state.env_state.qpos[:, 1:])


def test_observations_match_gymnasium(case):
    env, ours = case["env"], case["ours"]
    errs = []
    for j, (obs0, ref) in enumerate(case["refs"]):
        st = env.state_from(case["qpos"][j], case["qvel"][j])
        np.testing.assert_allclose(env.obs(st), obs0, atol=1e-6)
        err = np.abs(ours["final_obs"][j] - ref["obs"])
        bound = _obs_bound(case["name"], ref["obs"])
        assert np.all(err <= bound), f"max |Δ| / bound = {(err / bound).max():.2f} at step {np.argmax((err / bound).max(1))}"
        errs.append((err.max(), (err / bound).max()))
        done = ours["terminated"][j] | ours["truncated"][j]
        # Auto-reset: the returned obs is the final one unless the episode ended.
        np.testing.assert_array_equal(ours["obs"][j][~done], ours["final_obs"][j][~done])
        reset_obs = np.concatenate([ours["qpos"][j][done][:, 1:], ours["qvel"][j][done]], axis=1)
        np.testing.assert_array_equal(ours["obs"][j][done], reset_obs)
    print(f"{case['name']}: over {N}x{T} steps max |obs - gymnasium obs| = {max(e for e, _ in errs):.2e}, "
          f"max |Δ| / bound = {max(r for _, r in errs):.2f}")


def test_rewards_and_flags_match_gymnasium(case):
    ours = case["ours"]
    for j, (_, ref) in enumerate(case["refs"]):
        np.testing.assert_array_equal(ours["terminated"][j], ref["terminated"])
        np.testing.assert_array_equal(ours["truncated"][j], ref["truncated"])
        np.testing.assert_allclose(ours["reward"][j], ref["reward"], atol=REW_ATOL, rtol=0)


def test_falls_terminate_at_gymnasiums_step(case):
    """Full-range random actions make every rollout fall; the first fall is at the same step."""
    ours = case["ours"]
    for j, (_, ref) in enumerate(case["refs"]):
        assert ref["terminated"].any(), "expected a fall within the rollout"
        first = int(np.argmax(ref["terminated"]))
        assert int(np.argmax(ours["terminated"][j])) == first
        assert ours["terminated"][j].sum() == ref["terminated"].sum()
    # Truncation at the time limit: rollout 0 started 5 steps before it (unless it fell first).
    if not ours["terminated"][0][:5].any():
        assert ours["truncated"][0][4] and not ours["truncated"][0][:4].any()


def test_sparse_rewards(case):
    ours, sp = case["ours"], case["ours_sparse"]
    for k in ("final_obs", "terminated", "truncated", "qpos", "qvel"):
        np.testing.assert_array_equal(sp[k], ours[k])  # identical trajectory
    for j, (_, ref) in enumerate(case["refs"]):
        if case["name"] == "hopper":
            expected = ref["forward"]  # forward-velocity reward only
        else:
            expected = ref["reward"] - ref["survive"]  # Walker2d-v5 reward minus the alive bonus
        np.testing.assert_allclose(sp["reward"][j], expected, atol=REW_ATOL, rtol=0)
        # Dense minus sparse is exactly the healthy (and, for Hopper, control) terms.
        np.testing.assert_allclose(ours["reward"][j] - sp["reward"][j], ref["reward"] - expected, atol=1e-5)


def test_render():
    env, params = envs.make("walker2d")
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    try:
        img = env.render(state, params, width=64, height=48)
    except Exception as e:  # no OpenGL backend on this host
        pytest.skip(f"mujoco.Renderer unavailable: {e}")
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.max() > 0


# ------------------------------------------------------------------ HalfCheetah-v5
# One compiled rollout serves the dense and the sparse env (they differ only in params). HalfCheetah is
# chaotic under random torques: float32 round-off (~1e-4 after 10 full-range random steps) grows until a
# contact differs, ~15 steps later (JAX x64 matches MuJoCo C to 1e-13 over the same 10 steps, see
# envs/mujoco.py). So the actions are half-range and the rollouts 40 steps, where float32 stays within ~2e-4.
CHEETAH_T, CHEETAH_ACTION_SCALE = 40, 0.5


@pytest.fixture(scope="module")
def cheetah():
    env, params = envs.make("half_cheetah")
    _, sparse_params = envs.make("sparse_half_cheetah")
    rng = np.random.default_rng(SEED)
    nq, nv, nu = env.mj_model.nq, env.mj_model.nv, env.mj_model.nu
    qpos = (env.mj_model.qpos0 + rng.uniform(-0.1, 0.1, (N, nq))).astype(np.float32)  # v5's reset distribution
    qvel = (0.1 * rng.standard_normal((N, nv))).astype(np.float32)
    actions = (CHEETAH_ACTION_SCALE * rng.uniform(-1.0, 1.0, (N, CHEETAH_T, nu))).astype(np.float32)
    actions[1, :3] *= 3.0  # outside the box: MuJoCo clamps ctrl to [-1, 1], the control cost sees the raw action
    keys = jax.random.split(jax.random.PRNGKey(SEED), N)
    rollout = _make_rollout(env)
    ours = jax.device_get(rollout(keys, qpos, qvel, START_TIME, actions, params))
    ours_sparse = jax.device_get(rollout(keys, qpos, qvel, START_TIME, actions, sparse_params))
    refs = [_gym_rollout("HalfCheetah-v5", qpos[j], qvel[j], START_TIME[j], actions[j], {k: v[j] for k, v in ours.items()})
            for j in range(N)]
    return env, ours, ours_sparse, refs


def test_half_cheetah_matches_gymnasium(cheetah):
    env, ours, ours_sparse, refs = cheetah
    assert env.spec.obs_shape == (17,) and env.spec.action_dim == 6 and env.spec.max_episode_steps == 1000
    assert env.dt == pytest.approx(0.05)
    assert envs.make("sparse_half_cheetah")[0].spec == dataclasses.replace(env.spec, name="sparse_half_cheetah")
    for j, (_, ref) in enumerate(refs):
        np.testing.assert_allclose(ours["final_obs"][j], ref["obs"], atol=1e-3, rtol=0)
        np.testing.assert_allclose(ours["reward"][j], ref["reward"], atol=REW_ATOL, rtol=0)
        np.testing.assert_array_equal(ours["terminated"][j], ref["terminated"])  # never: HalfCheetah does not fall
        np.testing.assert_array_equal(ours["truncated"][j], ref["truncated"])
        # sparse_half_cheetah: the same trajectory, the forward reward only (no control cost)
        np.testing.assert_array_equal(ours_sparse["final_obs"][j], ours["final_obs"][j])
        np.testing.assert_allclose(ours_sparse["reward"][j], ref["forward"], atol=REW_ATOL, rtol=0)
    assert not ours["terminated"].any() and ours["truncated"][0][4] and ours["truncated"].sum() == 1
    print(f"half_cheetah: max |obs - gymnasium obs| over {N}x{CHEETAH_T} steps = "
          f"{max(np.abs(o - r['obs']).max() for o, (_, r) in zip(ours['final_obs'], refs)):.2e}")
