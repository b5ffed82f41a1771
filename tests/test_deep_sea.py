"""deep_sea against bsuite's own DeepSea environment: the same action mapping, and from the same actions the same
cells, rewards (move cost and treasure) and episode ends, step for step; deep_sea_stochastic's noise where bsuite
puts it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax.envs.deep_sea import bsuite_action_mapping

bsuite_deep_sea = pytest.importorskip("bsuite.environments.deep_sea", reason="pip install 'possjax[test]'")


def ours_from(env, actions):
    """Our env stepped through `actions` from a reset: (cell index, reward, terminated, final cell) per step."""
    def step(state, action):
        obs, state, reward, terminated, truncated, info = env.step(jax.random.PRNGKey(0), state, action)
        return state, (obs, reward, terminated, info["final_obs"])

    _, state = env.reset(jax.random.PRNGKey(0))
    return jax.device_get(jax.lax.scan(step, state, jnp.asarray(actions, jnp.int32))[1])


def theirs_from(env, actions):
    """bsuite's env through the same actions, reset after each episode, in our terms."""
    size = env.observation_spec().shape[0]
    cells, rewards, ends, finals = [], [], [], []
    env.reset()
    for action in actions:
        step = env.step(int(action))
        grid = step.observation.ravel()
        cell = int(grid.argmax()) if grid.any() else -1
        finals.append(cell)
        ends.append(step.last())
        rewards.append(step.reward)
        if step.last():
            grid = env.reset().observation.ravel()
            cell = int(grid.argmax())
        cells.append(cell)
    assert size * size == len(grid)
    return np.array(cells), np.array(rewards), np.array(ends), np.array(finals)


@pytest.mark.parametrize("size", [10, 21])
def test_deep_sea_steps_as_bsuite_does(size):
    ours_env, _ = envs.make("deep_sea", size=size)
    theirs_env = bsuite_deep_sea.DeepSea(size=size, mapping_seed=42)
    np.testing.assert_array_equal(bsuite_action_mapping(size), theirs_env._action_mapping)
    assert ours_env.spec.one_hot_size == size * size and ours_env.spec.max_episode_steps == size

    rng = np.random.default_rng(size)
    optimal = [theirs_env._action_mapping[r, r] for r in range(size)]  # right every step: the treasure
    actions = np.concatenate([rng.integers(0, 2, 30 * size), optimal, rng.integers(0, 2, 5 * size), optimal])
    cells, rewards, ends, finals = ours_from(ours_env, actions)
    cells_b, rewards_b, ends_b, finals_b = theirs_from(theirs_env, actions)
    np.testing.assert_array_equal(cells, cells_b)
    np.testing.assert_array_equal(finals, finals_b)
    np.testing.assert_array_equal(ends, ends_b)
    np.testing.assert_allclose(rewards, rewards_b, rtol=0, atol=1e-7)
    returns = np.add.reduceat(rewards, np.flatnonzero(np.r_[True, ends[:-1]]))
    assert np.isclose(returns.max(), 0.99) and ends.sum() == len(actions) // size


def test_deep_sea_stochastic_noise_is_where_bsuite_puts_it():
    """Rewards differ from the deterministic env's only in the last row's first and last cells (N(0, 1)), and a
    right move fails (the column stays) in about 1 of N."""
    size = 8
    noisy, _ = envs.make("deep_sea_stochastic", size=size)
    mapping = bsuite_action_mapping(size)
    rng = np.random.default_rng(0)

    def episode(key, actions):
        _, state = noisy.reset(key)

        def step(carry, inputs):
            state, key = carry
            k, key = jax.random.split(key)
            before = state.env_state
            obs, state, reward, *_ = noisy.step(k, state, inputs)
            return (state, key), (before.row, before.column, reward, inputs == before.action_mapping[before.row,
                                                                                                      before.column],
                                  state.env_state.column - before.column)

        return jax.lax.scan(step, (state, key), actions)[1]

    actions = jnp.asarray(rng.integers(0, 2, (400, size)), jnp.int32)
    row, col, reward, right, moved = jax.device_get(jax.vmap(episode)(jax.random.split(jax.random.PRNGKey(1), 400),
                                                                       actions))
    expected = np.where(right, -0.01 / size, 0.0) + ((col == size - 1) & right)
    noise = reward - expected
    at_ends = (row == size - 1) & ((col == 0) | (col == size - 1))
    assert np.all(np.abs(noise[~at_ends]) < 1e-6) and np.std(noise[at_ends]) > 0.5
    failed = right & (moved == 0) & (col < size - 1)
    assert abs(failed.sum() / (right & (col < size - 1)).sum() - 1 / size) < 0.03
    assert mapping.shape == (size, size)


class _Draws:
    """Stands in for bsuite's env RNG: hands out the step's uniform and normal numbers, the ones our env draws
    from its JAX key, so both envs take the same stochastic transitions and the same reward noise."""

    u = z = None

    def rand(self):
        return self.u

    def randn(self):
        return self.z


def test_deep_sea_stochastic_bad_episode_flag_is_bsuites():
    """From the same actions and the same random draws (bsuite's RNG replaced by our env's numbers), the same cells,
    rewards and episode ends, and each episode's bad flag (in every step's info, declared in the spec) is bsuite's:
    its `total_bad_episodes` counter grows by it as the episode ends."""
    size, steps = 10, 3_000
    ours_env, _ = envs.make("deep_sea_stochastic", size=size)
    assert ours_env.spec.episode_info == ("bad_episode",) and envs.make("deep_sea", size=4)[0].spec.episode_info == ()
    keys = jax.random.split(jax.random.PRNGKey(3), steps)

    def draws(key):  # our env's draws for a step with `key`: envs.core.step, then gymnax's step_env, split it
        k_reward, k_trans = jax.random.split(jax.random.split(key)[0])
        return jax.random.uniform(k_trans, (), minval=0, maxval=1), jax.random.normal(k_reward, ())

    uniform, normal = (np.asarray(x, np.float64) for x in jax.device_get(jax.vmap(draws)(keys)))

    theirs = bsuite_deep_sea.DeepSea(size=size, deterministic=False, mapping_seed=42)
    theirs._rng = _Draws()
    rng = np.random.default_rng(0)
    actions, cells, rewards, ends, total_bad, treasures = [], [], [], [], [], []
    theirs.reset()
    for t in range(steps):
        right = theirs._action_mapping[theirs._row, theirs._column]
        action = right if rng.random() < 0.97 else 1 - right  # mostly right: long stays on the diagonal
        theirs._rng.u, theirs._rng.z = uniform[t], normal[t]
        step = theirs.step(int(action))
        actions.append(action)
        rewards.append(step.reward)
        ends.append(step.last())
        grid = (theirs.reset() if step.last() else step).observation.ravel()
        cells.append(int(grid.argmax()))
        total_bad.append(theirs.bsuite_info()["total_bad_episodes"])
        treasures.append(theirs.bsuite_info()["denoised_return"])

    def step(state, inputs):
        key, action = inputs
        obs, state, reward, terminated, truncated, info = ours_env.step(key, state, action)
        return state, (obs, reward, terminated | truncated, info["bad_episode"])

    _, state = ours_env.reset(jax.random.PRNGKey(0))
    obs, reward, done, flag = jax.device_get(jax.lax.scan(step, state, (keys, jnp.asarray(actions, jnp.int32)))[1])
    np.testing.assert_array_equal(obs, cells)
    np.testing.assert_array_equal(done, ends)
    np.testing.assert_allclose(reward, rewards, rtol=0, atol=1e-5)
    ours_bad = flag[done]
    np.testing.assert_array_equal(np.cumsum(ours_bad), np.asarray(total_bad)[done])
    # Both kinds of episode, and the one the returns cannot tell: the treasure missed (a right move failed) in an
    # episode that is not bad.
    treasure = np.diff(np.r_[0, np.asarray(treasures)[done]]) > 0
    assert 0 < ours_bad.sum() < len(ours_bad) and treasure.any()
    assert (~ours_bad & ~treasure).any()
