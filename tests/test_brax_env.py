"""brax/<name>: the adapter steps as the bare brax env does, up to its termination, then auto-resets."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from possjax import envs

STEPS = 60


def test_inverted_pendulum_steps_as_brax_does():
    ours, _ = envs.make("brax/inverted_pendulum")
    assert ours.spec.obs_shape == (4,) and ours.spec.max_episode_steps == 1000
    assert (ours.spec.action_low, ours.spec.action_high) == ((-1.0,), (1.0,))
    theirs = ours.brax_env  # the bare env, none of brax's training wrappers
    state = jax.eval_shape(ours.reset, jax.random.PRNGKey(0))[1]
    assert all(leaf.size for leaf in jax.tree.leaves(state)), "no zero-size leaves (MJX's empty fields) in the state"

    def both(key):
        k_reset, k_run = jax.random.split(key)
        obs, state = ours.reset(k_reset)
        brax_state = theirs.reset(k_reset)
        action = jnp.ones(1)  # full push: the pole tips over within the rollout

        def step(states, k):
            obs, state, reward, terminated, truncated, info = ours.step(k, states[0], action)
            brax_state = theirs.step(states[1], action)
            return (state, brax_state), (info["final_obs"], reward, terminated, truncated,
                                         brax_state.obs, brax_state.reward, brax_state.done)

        _, out = jax.lax.scan(step, (state, brax_state), jax.random.split(k_run, STEPS))
        return (obs, brax_state.obs), out

    (first, brax_first), out = jax.device_get(jax.jit(both)(jax.random.PRNGKey(0)))
    final_obs, reward, terminated, truncated, brax_obs, brax_reward, brax_done = out
    np.testing.assert_array_equal(first, brax_first)
    end = int(np.argmax(brax_done > 0.5))  # brax's first termination; after it only ours resets
    assert brax_done[end] == 1.0 and 0 < end < STEPS - 1
    np.testing.assert_array_equal(final_obs[:end + 1], brax_obs[:end + 1])
    np.testing.assert_array_equal(reward[:end + 1], brax_reward[:end + 1])
    np.testing.assert_array_equal(terminated[:end + 1], brax_done[:end + 1] > 0.5)
    assert not truncated.any()
    assert not terminated[end + 1] and np.abs(final_obs[end + 1][:2]).max() < 0.1, "a new episode: cart and pole near 0"


def test_unknown_brax_env_lists_brax_envs():
    with pytest.raises(ValueError, match=r"brax has no env 'pendulum'; its envs: ant, .*inverted_pendulum"):
        envs.make("brax/pendulum")


@pytest.mark.skipif(int(mujoco.__version__.split(".")[0]) < 4, reason="brax 0.14's other pipelines start on MuJoCo 3")
def test_a_backend_that_cannot_start_on_this_mujoco_says_so():
    with pytest.raises(ValueError, match=r"brax/inverted_pendulum with env.backend=generalized cannot start on MuJoCo "
                                         r".*env.backend=mjx runs on it"):
        envs.make("brax/inverted_pendulum", backend="generalized")
