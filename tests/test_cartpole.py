"""CartPole against Gymnasium's CartPole-v1, and the env interface's auto-reset."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs


@pytest.fixture(scope="module")
def cartpole():
    env, params = envs.make("cartpole")
    return env, params, jax.jit(env.step)


def test_matches_gymnasium_step_by_step(cartpole):
    env, params, step = cartpole
    rng = np.random.default_rng(0)
    ref = gym.make("CartPole-v1")
    for episode in range(5):
        obs, state = env.reset(jax.random.PRNGKey(episode), params)
        ref.reset(seed=episode)
        ref.unwrapped.state = np.asarray(obs, np.float64)  # same initial state on both sides
        for t in range(500):
            action = int(rng.integers(2))
            ref_obs, ref_reward, ref_term, ref_trunc, _ = ref.step(action)
            obs, state, reward, term, trunc, info = step(jax.random.PRNGKey(t), state, action, params)
            np.testing.assert_allclose(info["final_obs"], ref_obs, rtol=1e-5, atol=1e-6)
            assert float(reward) == ref_reward
            assert (bool(term), bool(trunc)) == (ref_term, ref_trunc)
            if ref_term or ref_trunc:
                break
        assert ref_term, "random actions should end each episode by termination"


def test_truncates_at_500_steps_with_final_obs(cartpole):
    env, params, step = cartpole

    def balance(carry, key):  # a linear controller that keeps the pole up well past 500 steps
        obs, state = carry
        action = (obs[2] + 0.3 * obs[3] + 0.02 * obs[0] + 0.05 * obs[1] > 0).astype(jnp.int32)
        next_obs, state, reward, term, trunc, info = env.step(key, state, action, params)
        return (next_obs, state), (term, trunc, info["final_obs"], next_obs, state.time)

    obs, state = env.reset(jax.random.PRNGKey(3), params)
    _, (term, trunc, final_obs, next_obs, time) = jax.lax.scan(
        balance, (obs, state), jax.random.split(jax.random.PRNGKey(4), 501))
    assert not term[:500].any()
    assert np.flatnonzero(trunc).tolist() == [499]  # the 500th step truncates
    assert int(time[499]) == 0  # auto-reset started a new episode
    assert not np.allclose(final_obs[499], next_obs[499])  # final_obs is the old episode's last observation
    assert np.all(np.abs(next_obs[499]) <= 0.05)  # ... and obs the new episode's first


def test_stochastic_cartpole_noise_is_on_observations_only(cartpole):
    env, params, _ = cartpole
    noisy, noisy_params = envs.make("stochastic_cartpole")
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    clean_obs, clean_state = jax.vmap(env.reset, (0, None))(keys, params)
    noisy_obs, noisy_state = jax.vmap(noisy.reset, (0, None))(keys, noisy_params)
    true_obs = jnp.stack([noisy_state.env_state.x, noisy_state.env_state.x_dot,
                          noisy_state.env_state.theta, noisy_state.env_state.theta_dot], -1)
    noise = np.asarray(noisy_obs - true_obs)
    np.testing.assert_allclose(noise.std(0), 0.3, rtol=0.06)
    np.testing.assert_allclose(noise.mean(0), 0.0, atol=0.03)
    assert np.all(np.abs(true_obs) <= 0.05)  # the state itself starts as CartPole's does
    assert noisy.spec.name == "stochastic_cartpole" and noisy.spec.num_actions == 2


def test_unknown_env_lists_the_registered_names():
    with pytest.raises(ValueError, match="Registered envs: .*cartpole"):
        envs.make("cartpol")
