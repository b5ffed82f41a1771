"""Termination on observations (`EnvSpec.termination_on_obs`): the env's own test, carried by its spec.

The model-based agents read it for the transitions their state model imagines (observations, not env
states): `imagined_termination` and the `imagined_terminal` diagnostics. It must agree with the env's own
termination, and survive a wrapper (a new name, noisy observations) and an adapter (brax's hopper).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax.types import Transition
from possjax.agents import model_based
from possjax.envs.core import ObservationNoise
from possjax.envs.mujoco import HOPPER_HEALTHY, WALKER2D_HEALTHY, HealthyRanges, UnhealthyObservation
from test_ddpg import algo_cfg, filled_buffer


def random_states(env, count=2000, seed=0):
    """Physical states around standing, a tenth with Hopper's |qpos[2:]| < 100 bound broken, velocities up to 50."""
    rng = np.random.default_rng(seed)
    nq, nv = env.mj_model.nq, env.mj_model.nv
    qpos = rng.uniform(-0.4, 0.4, (count, nq)) + np.r_[0.0, 1.0, np.zeros(nq - 2)]
    qpos[:count // 10, 2:] = rng.uniform(-150, 150, (count // 10, nq - 2))
    qvel = rng.uniform(-50, 50, (count, nv))
    return jax.vmap(env.state_from)(qpos, qvel)


@pytest.mark.parametrize("name", ["hopper", "walker2d"])
def test_the_test_on_observations_matches_the_env(name):
    """Hopper's and Walker2d's test on obs agrees with the env's own is_healthy on the physical state
    (Hopper: wherever |qvel| < 100, which the clipped observation cannot show)."""
    env, _ = envs.make(name)
    states = random_states(env)
    expected = ~np.asarray(jax.vmap(env.is_healthy)(states))
    got = np.asarray(env.spec.termination_on_obs(jax.vmap(env.obs)(states)))
    assert 0.2 < expected.mean() < 0.9  # both outcomes are well represented
    np.testing.assert_array_equal(got, expected)


def test_each_env_states_its_own_rule():
    hopper, sparse, walker, cheetah = (envs.make(n)[0] for n in ("hopper", "sparse_hopper", "walker2d", "half_cheetah"))
    assert hopper.spec.termination_on_obs == UnhealthyObservation(HOPPER_HEALTHY, joints=4)  # qpos[2:] = obs[1:5]
    assert walker.spec.termination_on_obs == UnhealthyObservation(WALKER2D_HEALTHY, joints=7)
    assert sparse.spec.termination_on_obs == hopper.spec.termination_on_obs  # same dynamics, same termination
    assert cheetah.spec.termination_on_obs is None  # it never terminates
    assert envs.make("cartpole")[0].spec.termination_on_obs is None
    assert envs.make("gymnax/Pendulum-v1")[0].spec.termination_on_obs is None  # gymnax terminates on its states


def test_a_wrapped_hopper_keeps_the_rule():
    """ObservationNoise around Hopper, under a new name: the same test, the same answers, and the model-based
    agents' check and diagnostics find it."""
    hopper, _ = envs.make("hopper")
    noisy = ObservationNoise(hopper, std=0.1, name="noisy_hopper")
    assert noisy.spec.termination_on_obs is not None
    obs = jax.vmap(hopper.obs)(random_states(hopper, seed=1))
    np.testing.assert_array_equal(noisy.spec.termination_on_obs(obs), hopper.spec.termination_on_obs(obs))
    model_based.check(noisy.spec, algo_cfg("onestep", imagined_termination=True))
    mb = model_based.build(noisy.spec, algo_cfg("zerostep"))
    key = jax.random.PRNGKey(0)
    buffer = filled_buffer(Transition(obs[0], jnp.zeros(3), jnp.float32(0.0), obs[1], jnp.bool_(False),
                                      jnp.bool_(False)))
    metrics = jax.eval_shape(functools.partial(mb.diagnose, window=4), mb.agent.init(key), buffer, key)
    assert {"imagined_terminal", "argmax_terminal"} <= set(metrics)


def test_brax_hopper_terminates_where_its_observation_says():
    """brax/hopper, random actions over several episodes: the adapter's test on each step's final observation
    is brax's own termination of that step."""
    env, _ = envs.make("brax/hopper")
    assert env.spec.termination_on_obs == UnhealthyObservation(HOPPER_HEALTHY._replace(z=(0.7, float("inf"))), 4)

    def rollout(key):
        k_reset, k_run = jax.random.split(key)
        _, state = env.reset(k_reset)

        def step(state, k):
            k_act, k_step = jax.random.split(k)
            action = jax.random.uniform(k_act, (3,), jnp.float32, -1.0, 1.0)
            _, state, _, terminated, _, info = env.step(k_step, state, action)
            return state, (info["final_obs"], terminated)

        return jax.lax.scan(step, state, jax.random.split(k_run, 200))[1]

    final_obs, terminated = jax.device_get(jax.jit(rollout)(jax.random.PRNGKey(0)))
    assert 2 <= terminated.sum() < 100  # several episodes end within the rollout
    np.testing.assert_array_equal(env.spec.termination_on_obs(final_obs), terminated)


def test_brax_gives_the_rule_only_where_the_env_has_it():
    walker, _ = envs.make("brax/walker2d")
    assert walker.spec.termination_on_obs == UnhealthyObservation(WALKER2D_HEALTHY, 7)  # brax's ranges are v5's
    assert envs.make("brax/hopper", terminate_when_unhealthy=False)[0].spec.termination_on_obs is None
    assert envs.make("brax/inverted_pendulum")[0].spec.termination_on_obs is None


def test_an_open_end_is_not_tested():
    rule = UnhealthyObservation(HealthyRanges(z=(0.5, None), angle=(None, 1.0)), joints=1)
    obs = jnp.array([[1e30, -1e30], [0.5, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(rule(obs), [False, True, True])
