"""The MLP's hand-written matmul backward pass equals autodiff of a plain x @ w."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax.networks import MLP, matmul


@pytest.mark.parametrize("x_shape, w_shape", [
    ((256, 4), (4, 128)),  # in < out: the x^T g orientation
    ((256, 128), (128, 2)),  # in > out: the barrier'd (g^T x)^T orientation
    ((3, 7, 5), (5, 6)),  # extra leading axes are flattened into the batch
    ((5,), (5, 3)),  # a single unbatched vector (acting)
])
def test_matmul_value_and_gradients_match_autodiff(x_shape, w_shape):
    kx, kw, kg = jax.random.split(jax.random.PRNGKey(0), 3)
    x, w = jax.random.normal(kx, x_shape), jax.random.normal(kw, w_shape)
    cotangent = jax.random.normal(kg, (*x_shape[:-1], w_shape[1]))
    ours, ours_vjp = jax.vjp(matmul, x, w)
    ref, ref_vjp = jax.vjp(jnp.matmul, x, w)
    np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6)
    for a, b in zip(jax.jit(ours_vjp)(cotangent), ref_vjp(cotangent)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_mlp_gradient_matches_plain_flax_maths():
    net = MLP(hidden=16, layers=2, out=3)
    params = net.init(jax.random.PRNGKey(1), jnp.zeros(4))
    x = jax.random.normal(jax.random.PRNGKey(2), (32, 4))

    def plain(p, x):  # the same network with jnp's own matmul
        layers = [p["params"][f"Dense_{i}"] for i in range(3)]
        for layer in layers[:-1]:
            x = jax.nn.relu(x @ layer["kernel"] + layer["bias"])
        return x @ layers[-1]["kernel"] + layers[-1]["bias"]

    loss = lambda f: lambda p: jnp.sum(f(p, x) ** 2)
    np.testing.assert_allclose(net.apply(params, x), plain(params, x), rtol=1e-6, atol=1e-6)
    chex.assert_trees_all_close(jax.jit(jax.grad(loss(net.apply)))(params), jax.grad(loss(plain))(params),
                                rtol=1e-5, atol=1e-5)


def test_the_conv_torso_reads_the_flat_grid_back_as_its_image():
    """`algo.torso=conv` on MinAtar: one 3×3 VALID convolution of 16 filters (ReLU) on the 10×10×4 image that
    the flat observation is, then the MLP: checked against the convolution written out with numpy, for a batch
    and for one unbatched observation."""
    from possjax import ConfigError, agents, envs
    from possjax.hyper import typed
    from possjax.networks import q_network

    spec = envs.make("gymnax/Breakout-MinAtar")[0].spec
    assert spec.obs_grid == (10, 10, 4) and spec.obs_shape == (400,)
    cfg = typed(agents.get("dqn").CONFIGS, {"name": "dqn", "torso": "conv", "hidden": 32})
    net = q_network(cfg, spec.num_actions, spec)
    obs = jax.random.bernoulli(jax.random.PRNGKey(1), 0.3, (5, 400))
    params = net.init(jax.random.PRNGKey(0), obs[0])
    p = jax.tree.map(np.asarray, params["params"])
    assert p["Conv_0"]["kernel"].shape == (3, 3, 4, 16) and p["Dense_0"]["kernel"].shape == (8 * 8 * 16, 32)

    def by_hand(x):
        image = np.asarray(x, np.float64).reshape(10, 10, 4)
        conv = np.zeros((8, 8, 16))
        for i in range(8):
            for j in range(8):
                conv[i, j] = np.einsum("abc,abcf->f", image[i:i + 3, j:j + 3], p["Conv_0"]["kernel"])
        h = np.maximum(conv + p["Conv_0"]["bias"], 0).reshape(-1)
        h = np.maximum(h @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"], 0)
        return h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]

    expected = np.stack([by_hand(x) for x in obs])
    np.testing.assert_allclose(net.apply(params, obs), expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(net.apply(params, obs[2]), expected[2], rtol=1e-4, atol=1e-5)
    with pytest.raises(ConfigError, match="algo.torso=conv reads an image observation, but env=cartpole"):
        agents.get("dqn").check(envs.make("cartpole")[0].spec, cfg)
