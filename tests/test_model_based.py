"""Zero-step and one-step possibilistic model-based learning (thesis Chapter 5, Algorithms 3-4).

Hand-computed targets use `layers=0` networks (one linear layer each) whose weights
are set by hand, and state models of zero spread, so every number below can be
checked on paper. Tiny continuous env `Point` comes from test_ddpg.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import ConfigError, compose_config, train
from possjax.agents import Transition, model_based
from test_ddpg import POINT, Point, algo_cfg, hand_actor_critic, linear

GAMMA = 0.9


def imagine(mb):
    """`mb.imagine`, compiled (much faster than op-by-op here)."""
    return jax.jit(mb.imagine)


def f32(*x):
    return jnp.asarray(x, jnp.float32)


def one_transition(terminated=False, truncated=False):
    """s = 1.0, a = 0.3, r = 2.0, s' = 1.5."""
    return Transition(obs=f32([1.0]), action=f32([0.3]), reward=f32(2.0), next_obs=f32([1.5]),
                      terminated=jnp.array([terminated]), truncated=jnp.array([truncated]))


def hand_agent(name, state_model, **overrides):
    """μ ≡ 0.5, Q(s, a) = 2 s + 4 a + 1, g(s, a, s') = s + 2 a + 3 s' + 0.5, and a state
    model of zero spread predicting s' = s + 0.2 (Gaussian: log σ at its floor, e^-30;
    quantile: both bounds equal)."""
    cfg = algo_cfg(name, layers=0, gamma=GAMMA, state_model=state_model, min_log_std=-30.0, **overrides)
    mb = model_based.build(Point.spec, cfg)
    state = mb.agent.init(jax.random.PRNGKey(0))
    if state_model == "gaussian":  # outputs [mean of s' - s, log σ]
        model = linear([[0.0, 0.0], [0.0, 0.0]], [0.2, -1e3])
    else:  # two stacked networks, each outputting its quantile of s' - s
        model = jax.tree.map(lambda x: jnp.stack([x, x]), linear([[0.0], [0.0]], [0.2]))
    state = state._replace(ac=hand_actor_critic(state.ac), model=model,
                           reward=linear([[1.0], [2.0], [3.0]], [0.5]))
    return mb, state


@pytest.mark.parametrize("state_model", ["gaussian", "quantile"])
def test_onestep_target_is_the_hand_computed_two_step_return(state_model):
    mb, state = hand_agent("onestep", state_model, samples=4)
    key = jax.random.PRNGKey(3)
    obs, action, target, y = imagine(mb)(state, one_transition(), key)
    # μ(s') = 0.5; S = 1.5 + 0.2 = 1.7; R = g(1.5, 0.5, 1.7) = 1.5 + 1 + 5.1 + 0.5 = 8.1;
    # Q⁻(S, μ(S)) = 2(1.7) + 4(0.5) + 1 = 6.4;  y = 2 + 0.9 (8.1) + 0.81 (6.4) = 14.474.
    np.testing.assert_allclose(target, [14.474], rtol=1e-5)
    assert y.shape == (4, 1)
    np.testing.assert_allclose(y, 14.474, rtol=1e-5)
    np.testing.assert_array_equal(obs, [[1.0]])  # regresses Q(s, a) of the real pair
    np.testing.assert_allclose(action, [[0.3]])
    # Truncated: still bootstraps. Terminated: nothing after s', the target is r.
    np.testing.assert_allclose(imagine(mb)(state, one_transition(truncated=True), key)[2], [14.474], rtol=1e-5)
    np.testing.assert_allclose(imagine(mb)(state, one_transition(terminated=True), key)[2], [2.0], rtol=1e-6)


@pytest.mark.parametrize("state_model", ["gaussian", "quantile"])
def test_zerostep_target_radius_0_one_sample(state_model):
    mb, state = hand_agent("zerostep", state_model, radius=0.0, neighbours=1, samples=1)
    obs, action, target, y = imagine(mb)(state, one_transition(), jax.random.PRNGKey(4))
    # s* = s = 1.0, a* = μ(s*) = 0.5, s' = 1.2; g(1.0, 0.5, 1.2) = 1 + 1 + 3.6 + 0.5 = 6.1;
    # Q⁻(1.2, 0.5) = 2.4 + 2 + 1 = 5.4;  y = 6.1 + 0.9 (5.4) = 10.96.
    np.testing.assert_allclose(target, [10.96], rtol=1e-5)
    assert y.shape == (1, 1, 1)  # [samples, neighbours, batch]
    np.testing.assert_allclose(obs, [[1.0]])  # Section 5.1: Q(s*, a*), the neighbour pair
    np.testing.assert_allclose(action, [[0.5]])

    # Several neighbours and samples at radius 0: all the same target, one row per neighbour.
    mb, state = hand_agent("zerostep", state_model, radius=0.0, neighbours=3, samples=4)
    obs, action, target, y = imagine(mb)(state, one_transition(), jax.random.PRNGKey(4))
    assert y.shape == (4, 3, 1) and target.shape == (3,) and obs.shape == (3, 1)
    np.testing.assert_allclose(target, 10.96, rtol=1e-5)

    # Algorithm 3 line 36's reading regresses the real pair (s, a) instead.
    mb, state = hand_agent("zerostep", state_model, radius=0.0, neighbours=1, samples=1, zerostep_q_at="real")
    obs, action, target, _ = imagine(mb)(state, one_transition(), jax.random.PRNGKey(4))
    np.testing.assert_allclose(target, [10.96], rtol=1e-5)
    np.testing.assert_allclose(action, [[0.3]])


@pytest.mark.parametrize("name", ["zerostep", "onestep"])
@pytest.mark.parametrize("state_model", ["gaussian", "quantile"])
def test_max_over_samples_is_never_below_the_mean_target(name, state_model):
    cfg = algo_cfg(name, state_model=state_model, samples=6, radius=0.5)
    mb = model_based.build(Point.spec, cfg)
    state = mb.agent.init(jax.random.PRNGKey(0))
    keys = jax.random.split(jax.random.PRNGKey(1), 5)
    batch = Transition(jax.random.normal(keys[0], (64, 1)), jax.random.uniform(keys[1], (64, 1), minval=-1),
                       jax.random.normal(keys[2], (64,)), jax.random.normal(keys[3], (64, 1)),
                       jnp.zeros(64, bool), jnp.zeros(64, bool))
    _, _, target, y = imagine(mb)(state, batch, keys[4])
    assert y.shape[0] == 6
    np.testing.assert_array_equal(target, y.max(0).reshape(-1))
    assert np.all(target >= y.mean(0).reshape(-1) - 1e-6)
    assert np.mean(np.asarray(y.max(0) - y.mean(0))) > 0  # samples differ: the max is optimistic


def test_neighbours_are_uniform_in_the_eps_ball():
    centre = jnp.array([[1.0, -2.0, 0.5]])
    points = model_based.ball(jax.random.PRNGKey(0), centre, 0.05, 20000)  # [K, 1, 3]
    dist = np.linalg.norm(np.asarray(points - centre), axis=-1)
    assert dist.max() <= 0.05 + 1e-6
    np.testing.assert_allclose(dist.mean(), 0.05 * 3 / 4, rtol=0.02)  # E|x| = r d / (d + 1) in a d-ball
    np.testing.assert_allclose(np.asarray(points - centre).mean((0, 1)), 0.0, atol=1e-3)


def test_losses_by_hand():
    np.testing.assert_allclose(model_based.pinball(f32(1.0), f32(0.0), 0.1), 0.1)  # under-predicts: τ e
    np.testing.assert_allclose(model_based.pinball(f32(0.0), f32(1.0), 0.1), 0.9)  # over-predicts: (1 - τ)|e|
    nll = model_based.gaussian_nll(f32([1.0, 0.0]), f32([0.0, 0.0]), jnp.log(f32([2.0, 1.0])))
    np.testing.assert_allclose(nll, np.log(2.0) + 1 / 8, rtol=1e-6)


@pytest.mark.parametrize("state_model", ["gaussian", "quantile"])
def test_state_models_fit_a_noisy_transition(state_model):
    """s' = s + a + U(-1, 1): the Gaussian learns mean s + a and σ² = 1/3; the quantile
    networks the 0.1 and 0.9 quantiles s + a ∓ 0.8."""
    cfg = algo_cfg("onestep", state_model=state_model, hidden=32, lr=1e-2)
    model = model_based.state_model(Point.spec, cfg)
    import optax

    opt = optax.adam(1e-2)

    def data(key):
        k1, k2, k3 = jax.random.split(key, 3)
        s, a = jax.random.uniform(k1, (256, 1), minval=-1), jax.random.uniform(k2, (256, 1), minval=-1)
        return s, a, s + a + jax.random.uniform(k3, (256, 1), minval=-1)

    def step(carry, key):
        params, opt_state = carry
        loss, grads = jax.value_and_grad(model.loss)(params, *data(key))
        updates, opt_state = opt.update(grads, opt_state)
        return (optax.apply_updates(params, updates), opt_state), loss

    params = model.init(jax.random.PRNGKey(0))
    (params, _), _ = jax.jit(lambda c, k: jax.lax.scan(step, c, k))((params, opt.init(params)),
                                                                    jax.random.split(jax.random.PRNGKey(1), 1500))
    s, a = jnp.full((1, 1), 0.2), jnp.full((1, 1), -0.5)
    samples = np.asarray(model.sample(params, s, a, jax.random.PRNGKey(2), 20000))[:, 0, 0] + 0.3
    if state_model == "gaussian":
        np.testing.assert_allclose([samples.mean(), samples.std()], [0.0, np.sqrt(1 / 3)], atol=0.08)
    else:  # uniform between the learned bounds -0.8 and 0.8
        np.testing.assert_allclose([samples.min(), samples.max()], [-0.8, 0.8], atol=0.1)


def test_plan_every_is_counted_in_updates_and_checked():
    assert model_based.make(Point.spec, algo_cfg("onestep")).plan_every == 5  # 50 env steps / train_every 10
    assert model_based.make(Point.spec, algo_cfg("zerostep", plan_every=20, train_every=2)).plan_every == 10
    with pytest.raises(ConfigError, match=r"algo.plan_every \(45\) must be a positive multiple of algo.train_every \(10\)"):
        train(None, compose_config(["env.name=point", "algo=onestep", "algo.plan_every=45"]), progress=False)
    with pytest.raises(ConfigError, match="algo.state_model must be one of gaussian, quantile"):
        train(None, compose_config(["env.name=point", "algo=zerostep", "algo.state_model=uniform"]), progress=False)


def test_onestep_learns_point():
    """The whole agent through the training loop (one compile); plans every 10 env steps here."""
    result = train(jax.random.PRNGKey(0), compose_config(POINT + ["algo=onestep", "algo.plan_every=10"]),
                   progress=False)
    first = np.mean([result.returns(s)[:10].mean() for s in range(3)])
    last = np.mean(result.summary["mean_return_last_20_episodes"])
    updates = result.updates
    print(f"onestep on point: first 10 episodes {first:.1f}, last 20 {last:.1f}, "
          f"model loss {updates['model_loss'][-3:].mean():.2f}, reward loss {updates['reward_loss'][-3:].mean():.4f}")
    assert {"plan_loss", "plan_optimism", "model_loss", "reward_loss"} <= set(updates)
    assert first < -25 and last > -12
    assert updates["reward_loss"][-3:].mean() < 0.05  # r = -|s' - 1| is a function of s'
