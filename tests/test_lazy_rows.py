"""`lazy_rows`: a one-hot first layer trained row by row is lazy Adam with the exact Polyak target.

The reference is built from the dense agent itself: its update, with the kernel rows the batch's observations do
not index put back as they were (lazy Adam changes nothing there), and the target made again by dense Polyak
from those online weights. The lazy agent's target, with every row brought up to date, must be that target.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import ConfigError, agents, envs, lazy_rows
from possjax.types import Transition
from possjax.hyper import as_dict

SIZE = 6  # DeepSea 6×6: 36 one-hot states
SPEC = envs.make("deep_sea", size=SIZE)[0].spec
BATCH = 16  # a batch that reads fewer rows than there are


def algo_cfg(name, **changes):
    small = dict(hidden=8, batch_size=BATCH, tau=0.3, lr=0.05)  # large steps make a wrong row visible
    if name in ("ensemble", "mv_ensemble"):
        small["size"] = 3
    return as_dict(agents.config_class(name), **{**small, **changes})


def batch(key):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    obs = jax.random.randint(k1, (BATCH,), -1, 12)  # rows 0..11 only, and some all-zero observations
    return Transition(obs, jax.random.randint(k2, (BATCH,), 0, 2), jax.random.normal(k3, (BATCH,)),
                      (obs + 1) % 14, jax.random.bernoulli(k4, 0.2, (BATCH,)), jnp.zeros((BATCH,), bool))


def kernel_paths(tree):
    return [p for p, _ in jax.tree_util.tree_leaves_with_path(tree) if lazy_rows._is_kernel(p)]


def reference_update(dense, state, b, key, tau):
    """Lazy Adam and dense Polyak, from the dense agent's update."""
    touched = (jnp.arange(SIZE * SIZE)[:, None] == b.obs[None, :]).any(axis=1)  # the rows the batch observes
    new, metrics = dense.update(state, b, key)
    keep = lambda path, old, fresh: jnp.where(touched[:, None], fresh, old) if lazy_rows._is_kernel(path) else fresh
    params = jax.tree_util.tree_map_with_path(keep, state.params, new.params)
    opt_state = jax.tree_util.tree_map_with_path(keep, state.opt_state, new.opt_state)
    target = jax.tree.map(lambda o, t: tau * o + (1 - tau) * t, params, state.target_params)
    return new._replace(params=params, opt_state=opt_state, target_params=target), metrics


def up_to_date(state, tau):
    """The lazy state's target with every row brought up to date."""
    return lazy_rows.LazyRows(SIZE * SIZE, BATCH).up_to_date(state, tau)


@pytest.mark.parametrize("name, changes", [
    ("dqn", {}),
    ("pdqn", {"max_grad_norm": 0.5}),  # the clipped chain: its global norm is the dense one
    ("ensemble", {}),
    ("mv_ensemble", {}),
])
def test_lazy_rows_is_lazy_adam_with_the_exact_polyak_target(name, changes):
    module, tau = agents.get(name), 0.3
    dense = module.make(SPEC, algo_cfg(name, **changes))
    lazy = module.make(SPEC, algo_cfg(name, lazy_rows=True, **changes))
    ref_state = dense.init(jax.random.PRNGKey(0))
    lazy_state = lazy.init(jax.random.PRNGKey(0))
    ref_update, lazy_update = jax.jit(lambda s, b, k: reference_update(dense, s, b, k, tau)), jax.jit(lazy.update)
    for i in range(6):
        b, key = batch(jax.random.PRNGKey(10 + i)), jax.random.PRNGKey(100 + i)
        ref_state, ref_metrics = ref_update(ref_state, b, key)
        lazy_state, lazy_metrics = lazy_update(lazy_state, b, key)
        np.testing.assert_allclose(lazy_metrics["loss"], ref_metrics["loss"], rtol=2e-5)
    for got, want in [(lazy_state.params, ref_state.params), (lazy_state.opt_state, ref_state.opt_state),
                      (up_to_date(lazy_state, tau), ref_state.target_params)]:
        chex.assert_trees_all_close(got, want, rtol=2e-5, atol=1e-6)
    assert kernel_paths(lazy_state.params)  # the test did reach a one-hot kernel
    # No batch observes rows 12..: lazy Adam never moved them.
    first = agents.get(name).make(SPEC, algo_cfg(name, lazy_rows=True, **changes)).init(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(lazy_state.params["params"]["Dense_0"]["kernel"][..., 12:, :],
                                  first.params["params"]["Dense_0"]["kernel"][..., 12:, :])


def test_lazy_rows_is_refused_where_the_observation_is_not_one_hot():
    with pytest.raises(ConfigError, match="not one-hot"):
        agents.get("dqn").check(envs.make("cartpole")[0].spec, algo_cfg("dqn", lazy_rows=True))


def test_lazy_rows_is_refused_with_member_resampling():
    """A resampled member is a noisy copy of another, target included: the lazily stored rows cannot follow it."""
    with pytest.raises(ConfigError, match="resample_below"):
        agents.get("mv_ensemble").check(SPEC, algo_cfg("mv_ensemble", lazy_rows=True, resample_below=0.01))
