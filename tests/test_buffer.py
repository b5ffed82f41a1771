"""The ring replay buffer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import buffer
from possjax.types import Transition


def transition(i):
    return Transition(jnp.full((2,), i, jnp.float32), jnp.int32(i), jnp.float32(i), jnp.full((2,), i + 0.5),
                      jnp.bool_(i % 2 == 0), jnp.bool_(i % 3 == 0))


def test_ring_overwrites_oldest_and_keeps_flags_apart():
    buf = buffer.init(transition(0), capacity=4)
    for i in range(1, 7):
        buf = buffer.add(buf, transition(i))
    assert int(buf.size) == 4 and int(buf.position) == 2
    assert buf.data.action.tolist() == [5, 6, 3, 4]
    assert buf.data.terminated.tolist() == [False, True, False, True]
    assert buf.data.truncated.tolist() == [False, True, True, False]
    np.testing.assert_array_equal(buf.data.next_obs[:, 0], [5.5, 6.5, 3.5, 4.5])


def test_sample_draws_only_filled_slots_uniformly():
    buf = buffer.init(transition(0), capacity=100)
    for i in range(1, 4):
        buf = buffer.add(buf, transition(i))
    batch = jax.jit(buffer.sample, static_argnums=2)(buf, jax.random.PRNGKey(0), 3000)
    counts = np.bincount(np.asarray(batch.action), minlength=4)
    assert counts[0] == 0 and set(np.flatnonzero(counts)) == {1, 2, 3}
    assert np.all(np.abs(counts[1:] / 3000 - 1 / 3) < 0.04)
    np.testing.assert_array_equal(batch.reward, batch.action.astype(np.float32))  # rows stay whole


def test_a_transition_shaped_unlike_the_example_is_refused_while_tracing():
    buf = buffer.init(transition(0), capacity=4)
    wrong = transition(1)._replace(obs=jnp.zeros((3,)))
    with pytest.raises(AssertionError, match=r"shape \(3,\) but expected \(2\)"):
        jax.jit(buffer.add)(buf, wrong)


def step(reward, terminated=False, truncated=False):
    return Transition(jnp.zeros(1), jnp.zeros(1), jnp.float32(reward), jnp.zeros(1), jnp.bool_(terminated),
                      jnp.bool_(truncated))


add = jax.jit(buffer.add)  # one compile for the loops below (op by op, each add dispatches a dozen ops)


def test_observed_returns_walk_each_episode_to_its_end_across_the_wrap():
    # Episodes: [1, 2, 3 terminated], [4, 5 truncated], [6, 7 still running]; capacity 6, so 1 is overwritten by 7.
    buf = buffer.init(step(0.0), capacity=6)
    for args in [(1,), (2,), (3, True), (4,), (5, False, True), (6,), (7,)]:
        buf = add(buf, step(*args))
    assert buf.data.reward.tolist() == [7, 2, 3, 4, 5, 6] and int(buf.position) == 1
    returns, steps, last = jax.jit(buffer.observed_returns, static_argnums=(2, 3))(buf, jnp.arange(6), 0.5, 10)
    # slot 0: 7 (running, newest); 1: 2 + 3/2; 2: 3; 3: 4 + 5/2; 4: 5; 5: 6 + 7/2 (wraps to slot 0)
    np.testing.assert_allclose(returns, [7.0, 3.5, 3.0, 6.5, 5.0, 9.5])
    assert steps.tolist() == [1, 2, 1, 2, 1, 2] and last.tolist() == [0, 2, 2, 4, 4, 0]
    # A horizon shorter than the episode stops the walk there.
    returns, steps, last = jax.jit(buffer.observed_returns, static_argnums=(2, 3))(buf, jnp.array([1, 3]), 0.5, 1)
    np.testing.assert_allclose(returns, [2.0, 4.0])
    assert steps.tolist() == [1, 1] and last.tolist() == [1, 3]


def test_recent_indices_stay_in_the_window_and_cover_it():
    buf = buffer.init(step(0.0), capacity=6)
    for i in range(8):  # position 2: the newest slots are 1, 0, 5
        buf = add(buf, step(i))
    recent = jax.jit(buffer.recent_indices, static_argnums=(2, 3))
    assert set(np.asarray(recent(buf, jax.random.PRNGKey(0), 3000, 3)).tolist()) == {1, 0, 5}
    young = add(add(buffer.init(step(0.0), capacity=6), step(1)), step(2))  # a window wider than what is filled
    assert set(np.asarray(recent(young, jax.random.PRNGKey(1), 3000, 5)).tolist()) == {0, 1}
