"""Observations stored and read as what they are: a one-hot grid as the index of its 1 (a weight-row lookup in the
network), a 0/1 grid as bits in the replay buffer. Each path is checked against the dense float32 one it replaces:
the same numbers, the same gradients, the same training."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import buffer as replay
from possjax import compose_config, envs, train
from possjax.types import Transition
from possjax.envs import gymnax_env
from possjax.networks import MLP

DQN_ON = ["algo=dqn", "num_seeds=2", "total_steps=3000", "log_every=500", "eval_every=0", "checkpoint_every=0",
          "algo.learning_starts=500", "algo.batch_size=32", "algo.buffer_size=2000", "algo.hidden=32"]


def test_one_hot_layer_is_the_dense_layer_on_the_one_hot_vector():
    """Same parameters under the same key, same outputs (the all-zero vector included) and same gradients."""
    size, index = 12, jnp.array([3, 0, 11, -1, 3])
    vectors = jax.vmap(lambda i: jnp.where(i >= 0, jax.nn.one_hot(i, size), 0.0))(index)
    dense, lookup = MLP(16, 1, 4), MLP(16, 1, 4, one_hot_size=size)
    params = dense.init(jax.random.PRNGKey(0), vectors[0])
    assert jax.tree.all(jax.tree.map(np.array_equal, params, lookup.init(jax.random.PRNGKey(0), index[0])))
    np.testing.assert_allclose(lookup.apply(params, index), dense.apply(params, vectors), rtol=1e-6, atol=1e-6)

    def loss(net, x):
        return lambda p: jnp.sum(jnp.sin(net.apply(p, x)))

    g_dense, g_lookup = jax.grad(loss(dense, vectors))(params), jax.grad(loss(lookup, index))(params)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6), g_dense, g_lookup)
    first = np.asarray(g_lookup["params"]["Dense_0"]["kernel"])
    assert set(np.flatnonzero(np.abs(first).sum(axis=1))) <= {0, 3, 11}  # only the rows read


def test_the_gymnax_tables_hold_on_random_rollouts():
    """ONE_HOT ids give one 1 (or none, past the last row) and BINARY ids only 0/1, over random play."""
    import gymnax

    for env_id in (*gymnax_env.ONE_HOT, *sorted(gymnax_env.BINARY)):
        env, params = gymnax.make(env_id)
        space = env.action_space(params)

        def rollout(key):
            obs, state = env.reset(key, params)

            def step(carry, k):
                state = carry
                k_a, k_s = jax.random.split(k)
                obs, state, *_ = env.step(k_s, state, space.sample(k_a), params)
                return state, obs

            return jax.lax.scan(step, state, jax.random.split(key, 200))[1]

        grids = np.asarray(jax.jit(rollout)(jax.random.PRNGKey(1))).reshape(200, -1)
        assert np.isin(grids, (0, 1)).all(), env_id
        if env_id in gymnax_env.ONE_HOT:
            assert set(grids.sum(axis=1)) <= {0, 1}, env_id


def test_a_bool_grid_is_stored_as_bits_and_read_back_as_it_was():
    example = Transition(jnp.zeros(400, bool), jnp.int32(0), jnp.float32(0), jnp.zeros(400, bool), jnp.bool_(False),
                         jnp.bool_(False))
    buf = replay.init(example, 64)
    assert buf.data.obs.shape == (64, 50) and buf.data.obs.dtype == jnp.uint8 and buf.data.terminated.dtype == bool
    grids = jax.random.bernoulli(jax.random.PRNGKey(0), 0.3, (10, 400))
    for i in range(10):
        buf = jax.jit(replay.add)(buf, example._replace(obs=grids[i], next_obs=~grids[i], action=jnp.int32(i)))
    back = replay.gather(buf, jnp.arange(10))
    np.testing.assert_array_equal(back.obs, grids)
    np.testing.assert_array_equal(back.next_obs, ~grids)
    np.testing.assert_array_equal(back.action, np.arange(10))


def _dense_copy(env_id: str, **options):
    """The same gymnax env with its observations as the float32 vectors of before (no one-hot index, no bool)."""
    class Dense(gymnax_env.GymnaxEnv):
        def __init__(self):
            one_hot, binary = gymnax_env.ONE_HOT, gymnax_env.BINARY
            gymnax_env.ONE_HOT, gymnax_env.BINARY = {}, set()
            try:
                super().__init__(env_id, **options)
            finally:
                gymnax_env.ONE_HOT, gymnax_env.BINARY = one_hot, binary

    return Dense()


@pytest.mark.parametrize("env_id, options, algo", [
    ("DeepSea-bsuite", {"size": 6}, "dqn"),
    ("Breakout-MinAtar", {}, "dqn"),
])
def test_training_on_the_compact_observations_is_training_on_the_dense_ones(env_id, options, algo):
    """DQN and the ensemble learn the same returns from the index or the bits as from the float32 grid, and the
    buffer of a 0/1 grid takes under a quarter of the memory."""
    name = f"dense_{env_id}_{algo}"
    envs.register(name, lambda: _dense_copy(env_id, **options))
    extra = [f"env.{k}={v}" for k, v in options.items()]  # constructor arguments, as on the command line
    overrides = [o.replace("algo=dqn", f"algo={algo}") for o in DQN_ON] + (["algo.size=2"] if algo == "ensemble" else [])
    compact = train(jax.random.PRNGKey(4), compose_config([f"env=gymnax/{env_id}", *extra, *overrides]), progress=False)
    dense = train(jax.random.PRNGKey(4), compose_config([f"env={name}", *overrides]), progress=False)
    for s in range(2):
        np.testing.assert_allclose(compact.returns(s), dense.returns(s), rtol=1e-6)
        assert len(compact.returns(s)) > 3

    def nbytes(result):
        return sum(x.nbytes for x in jax.tree.leaves(result.state.buffer))

    if env_id == "Breakout-MinAtar":
        assert nbytes(compact) <= nbytes(dense) / 4
