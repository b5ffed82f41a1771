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
from possjax.types import Transition
from possjax import hyper, programs
from possjax.agents import model_based, planners, state_models
from possjax.agents.model_based import OneStepConfig, ZeroStepConfig
from possjax.envs.core import EnvSpec
from possjax.envs.mujoco import HOPPER_HEALTHY, UnhealthyObservation
from test_ddpg import POINT, Point, algo_cfg, filled_buffer, hand_actor_critic, linear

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


def mb_cfg(name, **overrides):
    """`algo_cfg` of zerostep or onestep, for tests parametrized over both: zerostep's own keys (radius,
    neighbours, ...) are left out for onestep, whose dataclass has none."""
    own = set(hyper.fields(ZeroStepConfig)) - set(hyper.fields(OneStepConfig))
    return algo_cfg(name, **{k: v for k, v in overrides.items() if name == "zerostep" or k not in own})


def hand_agent(name, state_model, **overrides):
    """μ ≡ 0.5, Q(s, a) = 2 s + 4 a + 1, g(s, a, s') = s + 2 a + 3 s' + 0.5, and a state
    model of zero spread predicting s' = s + 0.2 (Gaussian: log σ at its floor, e^-30;
    quantile: both bounds equal)."""
    cfg = mb_cfg(name, layers=0, gamma=GAMMA, state_model=state_model, min_log_std=-30.0, **overrides)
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
    cfg = mb_cfg(name, state_model=state_model, samples=6, radius=0.5)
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


@pytest.mark.parametrize("name, target", [("onestep", 14.474), ("zerostep", 10.96)])
def test_model_diagnostics_by_hand(name, target):
    """The hand agent above on copies of s = 1, a = 0.3, r = 2, s' = 1.5 (not terminal)."""
    mb, state = hand_agent(name, "gaussian", radius=0.0, neighbours=2, samples=3)
    transition = Transition(f32(1.0), f32(0.3), jnp.float32(2.0), f32(1.5), jnp.bool_(False), jnp.bool_(False))
    metrics = jax.jit(mb.diagnose, static_argnums=3)(state, filled_buffer(transition), jax.random.PRNGKey(0), 4)
    np.testing.assert_allclose(metrics["model_error"], (1.2 - 1.5) ** 2, rtol=1e-4)  # predicts s + 0.2
    np.testing.assert_allclose(metrics["reward_error"], (1.0 + 0.6 + 4.5 + 0.5 - 2.0) ** 2, rtol=1e-5)  # g(1, .3, 1.5)
    real = 2.0 + GAMMA * (2 * 1.5 + 4 * 0.5 + 1)  # r + γ Q⁻(s', μ⁻(s')) = 7.4
    np.testing.assert_allclose(metrics["target_gap"], target - real, rtol=1e-4)  # the imagined targets tested above
    assert "imagined_terminal" not in metrics  # Point has no termination predicate
    np.testing.assert_allclose(metrics["critic_q"], 2 * 1.0 + 4 * 0.3 + 1, rtol=1e-5)  # ddpg's diagnostics too


# Hopper's spec as the env states it (tests/test_termination.py checks its rule), short episodes.
HOPPER = EnvSpec(name="hopper", obs_shape=(11,), max_episode_steps=10, action_low=(-1.0,) * 3, action_high=(1.0,) * 3,
                 termination_on_obs=UnhealthyObservation(HOPPER_HEALTHY, joints=4))
STANDING = jnp.zeros(11).at[0].set(1.0)  # height z = obs[0] = 1, angle and the rest 0: healthy


def hand_hopper_agent(name, state_model="quantile", **overrides):
    """On Hopper's observation layout (obs[0] = height z): the agent and `hopper_state(...)` for it."""
    cfg = mb_cfg(name, layers=0, gamma=GAMMA, state_model=state_model, min_log_std=-30.0, radius=0.0, **overrides)
    return model_based.build(HOPPER, cfg)


def hopper_state(mb, slope, low, high, quantile=True):
    """μ ≡ 0, Q(s, a) = slope z + 1, g ≡ 1, and a state model that moves z by U(low, high) (quantile)
    or by `low` exactly (Gaussian, zero spread)."""
    state = mb.agent.init(jax.random.PRNGKey(0))
    actor, critic = linear(np.zeros((11, 3)), np.zeros(3)), linear(np.eye(14, 1) * slope, [1.0])
    if quantile:
        model = jax.tree.map(lambda *x: jnp.stack(x), linear(np.zeros((14, 11)), np.eye(11)[0] * low),
                             linear(np.zeros((14, 11)), np.eye(11)[0] * high))
    else:  # Gaussian: [mean of s' - s, log σ]
        model = linear(np.zeros((14, 22)), np.r_[low, np.zeros(10), np.full(11, -1e3)])
    ac = state.ac._replace(actor=actor, critic=critic, target_actor=actor, target_critic=critic)
    return state._replace(ac=ac, model=model, reward=linear(np.zeros((25, 1)), [1.0]))


@pytest.mark.parametrize("name", ["onestep", "zerostep"])
def test_argmax_terminal_shows_when_the_max_prefers_falls(name):
    """Imagined heights U(0.5, 0.9) from z = 1: half of them fall (z <= 0.7). With Q rising in z the max over
    5 samples picks a fall only when all 5 fall (1/32); with Q falling in z, unless none does (31/32)."""
    transition = Transition(STANDING, jnp.zeros(3), jnp.float32(0.0), STANDING, jnp.bool_(False), jnp.bool_(False))
    buf = filled_buffer(transition)
    mb = hand_hopper_agent(name, samples=5, neighbours=4)
    diagnose = jax.jit(mb.diagnose, static_argnums=3)
    for slope, expected in ((1.0, 1 / 32), (-1.0, 31 / 32)):
        metrics = diagnose(hopper_state(mb, slope, -0.5, -0.1), buf, jax.random.PRNGKey(2), 4)
        np.testing.assert_allclose(metrics["imagined_terminal"], 0.5, atol=0.05)
        np.testing.assert_allclose(metrics["argmax_terminal"], expected, atol=0.05)


@pytest.mark.parametrize("name", ["onestep", "zerostep"])
def test_imagined_termination_stops_the_bootstrap_at_an_imagined_fall(name):
    """An imagined successor at z = 0.5 (fallen): the thesis's target still adds γ Q⁻(S) = γ (1 - z); with
    imagined_termination it does not. One at z = 0.9 (standing) bootstraps either way.
    onestep: y = r + γ (g + γ Q⁻(S)) with r = 0; zerostep: y = g + γ Q⁻(s'); g ≡ 1."""
    transition = Transition(STANDING[None], jnp.zeros((1, 3)), f32(0.0), STANDING[None], jnp.array([False]),
                            jnp.array([False]))
    for on in (False, True):
        mb = hand_hopper_agent(name, "gaussian", samples=2, neighbours=1, imagined_termination=on)
        for fall, low in ((True, -0.5), (False, -0.1)):
            kept = 0.0 if (on and fall) else -low  # Q⁻(S) = 1 - z = -low
            expected = GAMMA * (1.0 + GAMMA * kept) if name == "onestep" else 1.0 + GAMMA * kept
            target = imagine(mb)(hopper_state(mb, -1.0, low, low, quantile=False), transition, jax.random.PRNGKey(5))[2]
            np.testing.assert_allclose(target, [expected], rtol=1e-5, err_msg=f"fall={fall} on={on}")


def test_imagined_termination_needs_a_predicate():
    with pytest.raises(ConfigError, match="algo.imagined_termination needs the env's termination predicate"):
        model_based.check(Point.spec, algo_cfg("onestep", imagined_termination=True))
    model_based.check(HOPPER, algo_cfg("zerostep", imagined_termination=True))


def test_neighbours_are_uniform_in_the_eps_ball():
    centre = jnp.array([[1.0, -2.0, 0.5]])
    points = planners.ball(jax.random.PRNGKey(0), centre, 0.05, 20000)  # [K, 1, 3]
    dist = np.linalg.norm(np.asarray(points - centre), axis=-1)
    assert dist.max() <= 0.05 + 1e-6
    np.testing.assert_allclose(dist.mean(), 0.05 * 3 / 4, rtol=0.02)  # E|x| = r d / (d + 1) in a d-ball
    np.testing.assert_allclose(np.asarray(points - centre).mean((0, 1)), 0.0, atol=1e-3)


def test_losses_by_hand():
    np.testing.assert_allclose(state_models.pinball(f32(1.0), f32(0.0), 0.1), 0.1)  # under-predicts: τ e
    np.testing.assert_allclose(state_models.pinball(f32(0.0), f32(1.0), 0.1), 0.9)  # over-predicts: (1 - τ)|e|
    nll = state_models.gaussian_nll(f32([1.0, 0.0]), f32([0.0, 0.0]), jnp.log(f32([2.0, 1.0])))
    np.testing.assert_allclose(nll, np.log(2.0) + 1 / 8, rtol=1e-6)


@pytest.mark.parametrize("state_model", ["gaussian", "quantile"])
def test_state_models_fit_a_noisy_transition(state_model):
    """s' = s + a + U(-1, 1): the Gaussian learns mean s + a and σ² = 1/3; the quantile
    networks the 0.1 and 0.9 quantiles s + a ∓ 0.8."""
    cfg = algo_cfg("onestep", state_model=state_model, hidden=32, lr=1e-2)
    model = state_models.state_model(Point.spec, hyper.typed(model_based.CONFIGS, cfg))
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
    assert model_based.plan_every(algo_cfg("onestep")) == 50  # env steps, as the config gives them
    typed = lambda cfg: hyper.typed(model_based.CONFIGS, cfg)  # noqa: E731
    assert programs.steps_per_block(typed(algo_cfg("zerostep", plan_every=20, train_every=2))) == 20
    assert programs.steps_per_block(typed(algo_cfg("onestep", plan_probability=0.1))) == 10  # no planning update: train_every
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
