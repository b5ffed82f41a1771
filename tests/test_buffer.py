"""The ring replay buffer."""

import jax
import jax.numpy as jnp
import numpy as np

from possjax import buffer
from possjax.agents.base import Transition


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
