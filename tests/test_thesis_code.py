"""protocol=thesis_code: every option it switches, against hand-computed values (docs/guides/thesis-code.md).

Direct function tests on tiny inputs; the one training run is DDPG on test_ddpg's `Point`, for the loop's
once-per-episode target update.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import ConfigError, compose_config, envs, train
from possjax.types import Transition
from possjax.agents import ddpg, ensemble, model_based, pdqn, planners
from omegaconf import OmegaConf

from possjax.config import CONFIG_DIR
from possjax.validation import check_values
from possjax.networks import MLP
from test_ddpg import POINT, Point, algo_cfg
from test_model_based import f32, hand_agent, imagine, one_transition


# ------------------------------------------------------------------ the preset


def test_thesis_code_sets_the_codes_values_and_the_command_line_still_wins():
    paper = compose_config(["algo=ensemble", "env=stochastic_cartpole"])
    code = compose_config(["algo=ensemble", "env=stochastic_cartpole", "protocol=thesis_code"])
    assert paper.protocol.name == "paper" and code.protocol.name == "thesis_code"  # paper is the default
    assert (paper.algo.hidden, paper.algo.conservative_target, paper.algo.weight_floor) == (128, "max_min", 0.0)
    assert (code.algo.hidden, code.algo.batch_size, code.algo.train_every, code.algo.activation) == (64, 128, 2, "sigmoid")
    assert (code.algo.conservative_target, code.algo.ema_prior, code.algo.weight_floor) == ("min_max", False, 0.001)
    assert (paper.env.time_limit, code.env.time_limit) == (None, 0)
    pd = compose_config(["algo=pdqn", "env=sparse_lunar_lander", "protocol=thesis_code", "algo.lr=3e-4"])
    assert (pd.algo.loss, pd.algo.hidden, pd.algo.train_every, pd.algo.buffer_size, pd.algo.lr) == (
        "mse_var", 64, 3, 1_000_000, 3e-4)
    assert (pd.env.time_limit, pd.env.terminal_reward) == (0, "awake")
    zs = compose_config(["algo=zerostep", "env=hopper", "protocol=thesis_code"]).algo  # onestep's and ddpg's too
    assert (zs.plan_probability, zs.reward_inputs, zs.neighbourhood, zs.neighbour_max, zs.target_update, zs.tau,
            zs.actor_output, zs.model_layers, zs.predict_delta) == (0.1, "ss", "cube", True, "episode", 0.1,
                                                                    "linear", 2, False)
    # the code has no run of dqn (nor atomic, mv_ensemble): thesis_code leaves it as dqn.yaml has it
    bad = compose_config(["algo=dqn", "protocol=thesis_code"])
    assert bad.algo == OmegaConf.load(CONFIG_DIR / "algo" / "dqn.yaml")
    bad.protocol.name = "thesis"
    with pytest.raises(ConfigError, match="protocol.name must be one of paper, thesis_code"):
        check_values(bad)


# ------------------------------------------------------------------ MV-PDQN


def test_mv_pdqn_code_losses_by_hand():
    # "Dkl": (μ - y)² + σ² = (1 - 3)² + 0.5; the target variance (7) plays no part
    assert float(pdqn.mse_var_loss(1.0, 0.5, 3.0, 7.0)) == pytest.approx(4.5)
    # "Wasserstein": ½ log(2π σ²) + (y - μ)² / 2σ² = ½ log 4π + 4/4
    assert float(pdqn.nll_loss(1.0, 2.0, 3.0, 7.0)) == pytest.approx(0.5 * np.log(4 * np.pi) + 1.0, rel=1e-6)
    # μ + β σ: σ = 0.1 and 2, β = 0.25
    scores = pdqn.action_scores(f32(1.0, 0.5), jnp.log(f32(0.01, 4.0)), "std", 0.25)
    np.testing.assert_allclose(scores, [1.025, 1.0], rtol=1e-6)


# ------------------------------------------------------------------ ensemble


def test_min_max_target_on_a_small_q_table():
    # next_q [B=1, N=2, A=2]: member 0 (1, 5), member 1 (4, 2); r = 1, γ = 0.5
    next_q, r, done = jnp.array([[[1.0, 5.0], [4.0, 2.0]]]), f32(1.0), jnp.array([False])
    # max_a min_j = max(1, 2) = 2 -> 2.0;  min_j max_a = min(5, 4) = 4 -> 3.0
    np.testing.assert_allclose(ensemble.ensemble_target(next_q, r, done, 0.5, "conservative"), [[2.0]])
    np.testing.assert_allclose(ensemble.ensemble_target(next_q, r, done, 0.5, "conservative", "min_max"), [[3.0]])
    np.testing.assert_allclose(ensemble.ensemble_target(next_q, r, jnp.array([True]), 0.5, "conservative", "min_max"),
                               [[1.0]])


def weights(losses_per_step, rule, p0=(1.0, 1.0), **options):
    """The possibility weights after each step of `update_log_possibility` (alpha 0.9)."""
    log_p, out = jnp.log(f32(*p0)), []
    for losses in losses_per_step:
        log_p = ensemble.update_log_possibility(log_p, f32(*losses), rule, 0.9, **options)
        out.append(np.exp(np.asarray(log_p)))
    return out


def test_prior_free_ema_on_a_few_steps():
    l5, l1 = -np.log(0.5), 0.0  # likelihoods ℓ = 0.5 and 1
    steps = [(0.0, 5.0), (l5, l1), (l5, l1)]
    # 1: ℓ = (1, e^-5), max pℓ = 1; max(0.9 (1, 1), (1, e^-5)) = (1, 0.9)
    # 2: ℓ = (0.5, 1), max pℓ = max(0.5, 0.9) = 0.9; ℓ/0.9 = (0.556, 1.111); max(0.9 (1, 0.9), ·) = (0.9, 1.111)
    #    capped at 1 -> (0.9, 1)
    # 3: max pℓ = max(0.45, 1) = 1; ℓ/1 = (0.5, 1); max(0.9 (0.9, 1), ·) = (0.81, 1)
    got = weights(steps, "ema", ema_prior=False)
    for a, b in zip(got, [(1.0, 0.9), (0.9, 1.0), (0.81, 1.0)]):
        np.testing.assert_allclose(a, b, rtol=1e-5)
    # The prose's EMA keeps the prior in the second term: step 2 gives p ℓ / max = (0.5/0.9, 0.9/0.9) = (0.556, 1),
    # then max(0.9 (1, 0.9), ·) = (0.9, 1); step 3: p ℓ = (0.45, 1) -> (0.45, 1), max(0.9 (0.9, 1), ·) = (0.81, 1).
    # The two differ where a weak member explains the batch best: p = (1, 0.01), ℓ = (0.5, 1).
    np.testing.assert_allclose(weights([(l5, l1)], "ema", p0=(1.0, 0.01), ema_prior=False)[0], (1.0, 1.0), rtol=1e-6)
    np.testing.assert_allclose(weights([(l5, l1)], "ema", p0=(1.0, 0.01))[0], (1.0, 0.02), rtol=1e-5)


def test_weight_floor_and_sum_normalisation():
    # Bayes, L = (0, 100): p = (1, e^-100) -> floored at 0.001; then L = (1, 0): p ℓ = (e^-1, 0.001),
    # / max -> (1, 0.001 e) = (1, 0.002718); without the floor the second weight is e^-99.
    got = weights([(0.0, 100.0), (1.0, 0.0)], "bayes", floor=0.001)
    np.testing.assert_allclose(got[0], (1.0, 0.001), rtol=1e-5)
    np.testing.assert_allclose(got[1], (1.0, 0.001 * np.e), rtol=1e-5)
    log_p = ensemble.update_log_possibility(jnp.log(f32(1.0, 1.0)), f32(0.0, 100.0), "bayes", 0.9)
    log_p = ensemble.update_log_possibility(log_p, f32(1.0, 0.0), "bayes", 0.9)
    np.testing.assert_allclose(log_p, (0.0, -99.0), rtol=1e-6)
    # sum normalisation after the rule and the floor: bayes (1, 0.5) -> (2/3, 1/3)
    np.testing.assert_allclose(weights([(0.0, -np.log(0.5))], "bayes", normalisation="sum")[0], (2 / 3, 1 / 3),
                               rtol=1e-6)
    # every default update stays exactly sup-normalised (the division by the max is exact)
    log_p = ensemble.update_log_possibility(jnp.log(f32(0.3, 1.0)), f32(2.0, 0.5), "ema", 0.9)
    assert float(log_p.max()) == 0.0


def test_avg_likelihood_ema_on_two_steps():
    # α = 0.9. 1: ℓ = (1, 1/3), mean 2/3, ℓ/mean = (1.5, 0.5); 0.1 p + 0.9 (1.5, 0.5) = (1.45, 0.55) -> clip (1, 0.55)
    # 2: ℓ = (1/3, 1) -> ℓ/mean = (0.5, 1.5); 0.1 (1, 0.55) + 0.9 (0.5, 1.5) = (0.55, 1.405) -> (0.55, 1)
    got = weights([(0.0, np.log(3.0)), (np.log(3.0), 0.0)], "avg_likelihood_ema")
    np.testing.assert_allclose(got[0], (1.0, 0.55), rtol=1e-5)
    np.testing.assert_allclose(got[1], (0.55, 1.0), rtol=1e-5)
    # and it never lets a weight fall below 0.1, however bad the loss
    np.testing.assert_allclose(weights([(0.0, 1e4)], "avg_likelihood_ema")[0], (1.0, 0.1), rtol=1e-5)


# ------------------------------------------------------------------ networks and the actor-critic


def test_sigmoid_hidden_activation_by_hand():
    net = MLP(hidden=2, layers=1, out=1, activation="sigmoid")
    params = {"params": {"Dense_0": {"kernel": f32([1.0, -1.0]), "bias": f32(0.0, 0.5)},
                         "Dense_1": {"kernel": f32([2.0], [3.0]), "bias": f32(0.25)}}}
    sig = lambda x: 1 / (1 + np.exp(-x))  # noqa: E731
    np.testing.assert_allclose(net.apply(params, f32(2.0)), [2 * sig(2.0) + 3 * sig(-1.5) + 0.25], rtol=1e-6)


def test_linear_actor_and_once_per_episode_target_update_by_hand():
    cfg = algo_cfg("ddpg", layers=0, actor_output="linear", target_update="episode", tau=0.1, noise=10.0)
    ac = ddpg.actor_critic(Point.spec, cfg)
    state = ac.init(jax.random.PRNGKey(0))
    actor = {"params": {"Dense_0": {"kernel": f32([3.0]), "bias": f32(0.5)}}}
    state = state._replace(actor=actor)
    np.testing.assert_allclose(ac.policy(actor, f32(1.0)), [3.5])  # net(s) itself, no tanh, outside [-1, 1]
    noisy = jax.vmap(lambda k: ac.act(state, f32(1.0), k, True))(jax.random.split(jax.random.PRNGKey(1), 64))
    assert np.abs(np.asarray(noisy)).max() > 5  # exploration noise is not clipped to the box
    batch = Transition(f32([1.0], [0.0]), f32([0.2], [-0.4]), f32(1.0, 0.0), f32([0.5], [0.25]),
                       jnp.zeros(2, bool), jnp.zeros(2, bool))
    after, _ = jax.jit(ac.update)(state, batch, None)
    # no Polyak step in the update
    chex.assert_trees_all_equal((after.target_actor, after.target_critic), (state.target_actor, state.target_critic),
                                strict=True)
    ended = ac.episode_end(after)  # target ← 0.1 online + 0.9 target
    for new, online, old in ((ended.target_critic, after.critic, state.target_critic),
                             (ended.target_actor, after.actor, state.target_actor)):
        for n, o, t in zip(jax.tree.leaves(new), jax.tree.leaves(online), jax.tree.leaves(old)):
            np.testing.assert_allclose(n, 0.1 * o + 0.9 * t, rtol=1e-6, atol=1e-7)
    assert ddpg.actor_critic(Point.spec, algo_cfg("ddpg")).episode_end is None  # per update, as before


def test_the_loop_updates_targets_exactly_when_an_episode_ends():
    """tau = 1: the target becomes the online network at each episode end. Point episodes of 3 steps here;
    a run of 12 steps ends with one (target == online), one of 13 steps with an update after it."""
    base = POINT + ["algo=ddpg", "algo.target_update=episode", "algo.tau=1.0", "num_seeds=1", "log_every=1",
                    "algo.train_every=1", "algo.learning_starts=0", "eval_every=0", "env.time_limit=3",
                    "algo.layers=0", "algo.batch_size=8"]  # no warm-up chunk: one compile, of linear networks
    ends = train(jax.random.PRNGKey(0), compose_config(base + ["total_steps=12"]), progress=False).state.agent
    later = train(jax.random.PRNGKey(0), compose_config(base + ["total_steps=13"]), progress=False).state.agent
    chex.assert_trees_all_equal(ends.actor, ends.target_actor, strict=True)
    assert not all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(later.critic),
                                                         jax.tree.leaves(later.target_critic)))
    # no episode ended in step 13: the target did not move
    chex.assert_trees_all_equal(later.target_critic, ends.target_critic, strict=True)


# ------------------------------------------------------------------ model-based


def test_reward_model_of_s_and_s_next_ignores_the_action():
    mb = model_based.build(Point.spec, algo_cfg("onestep", layers=0, reward_inputs="ss"))
    params = {"params": {"Dense_0": {"kernel": f32([1.0], [3.0]), "bias": f32(0.5)}}}
    for a in (-1.0, 0.7):  # R(s, s') = s + 3 s' + 0.5 = 1 + 4.5 + 0.5
        np.testing.assert_allclose(mb.reward_fn(params, f32([1.0]), f32([a]), f32([1.5])), [6.0])


def test_cube_neighbourhood():
    centre = jnp.array([[1.0, -2.0, 0.5]])
    offsets = np.asarray(planners.cube(jax.random.PRNGKey(0), centre, 0.05, 20000) - centre).reshape(-1, 3)
    assert np.abs(offsets).max() <= 0.05 + 1e-7
    np.testing.assert_allclose(np.abs(offsets).mean(0), 0.025, rtol=0.02)  # U(-ε, ε) per component: E|x| = ε/2
    assert (np.linalg.norm(offsets, axis=-1) > 0.05).mean() > 0.4  # corners outside the ε-ball (1 - π/6 = 0.48)


def test_zerostep_as_the_code_computes_it():
    """Radius 0, hand networks of test_model_based: every neighbour gives y = 10.96 at a* = μ⁻(s*) = 0.5.
    The code's reading: one target per real pair, max over neighbours and successors, at Q(s, a); a* from the
    target actor: with an online actor of NaNs the target is still 10.96 (the default a* = μ_φ(s*) would be NaN)."""
    mb, state = hand_agent("zerostep", "gaussian", radius=0.0, neighbours=3, samples=4, zerostep_q_at="real",
                           neighbour_max=True, neighbourhood="cube", neighbour_actor="target")
    state = state._replace(ac=state.ac._replace(actor=jax.tree.map(lambda x: jnp.full_like(x, jnp.nan), state.ac.actor)))
    obs, action, target, y = imagine(mb)(state, one_transition(), jax.random.PRNGKey(4))
    assert y.shape == (4, 3, 1) and target.shape == (1,)
    np.testing.assert_allclose(target, [10.96], rtol=1e-5)
    np.testing.assert_allclose(obs, [[1.0]])
    np.testing.assert_allclose(action, [[0.3]])  # the real (s, a)
    with pytest.raises(ConfigError, match="neighbour_max=true needs algo.zerostep_q_at=real"):
        model_based.check(Point.spec, algo_cfg("zerostep", neighbour_max=True))


def test_onestep_as_the_code_computes_it():
    """The imagined target pessimistic (min over successors) and used in place of the real one with p = 0.3.

    Quantile bounds s' - s ∈ [0, 0.4]: from s' = 1.5 the successors are S ∈ [1.5, 1.9] and
    y(S) = 2 + 0.9 (g(1.5, 0.5, S) + 0.9 Q⁻(S, 0.5)) = 2 + 0.9 (3 + 3 S) + 0.81 (2 S + 3), increasing in S.
    The real target with the hand networks Q = 2 s + 4 a + 1, μ⁻ = 0.5: y = r + 0.9 Q⁻(s', 0.5)."""
    batch = Transition(f32([1.0], [0.0]), f32([0.3], [-0.2]), f32(2.0, -1.0), f32([1.5], [0.4]),
                       jnp.zeros(2, bool), jnp.zeros(2, bool))
    mb, state = hand_agent("onestep", "quantile", samples=64, sample_aggregate="min", plan_probability=0.3,
                           target_update="episode")
    bounds = {"kernel": jnp.zeros((2, 2, 1)), "bias": f32([0.0], [0.4])}  # (lower, upper) quantile net: s' - s
    state = state._replace(model={"params": {"Dense_0": bounds}})
    _, _, target, y = imagine(mb)(state, batch, jax.random.PRNGKey(5))
    np.testing.assert_allclose(target, np.asarray(y).min(0), rtol=1e-6)
    lowest = 2 + 0.9 * (3 + 3 * 1.5) + 0.81 * (2 * 1.5 + 3)  # at S = 1.5: 13.61
    assert lowest <= float(target[0]) < lowest + 0.1 and float(np.asarray(y)[:, 0].max()) > lowest + 1.0

    keys = jax.random.split(jax.random.PRNGKey(7), 400)
    new, metrics = jax.jit(jax.vmap(mb.agent.update, in_axes=(None, None, 0)))(state, batch, keys)
    planned = np.asarray(metrics["planned"]) == 1.0
    assert 0.25 < planned.mean() < 0.35
    # real: Q(s, a) = (4.2, 0.2); y = (2 + 0.9 · 6, -1 + 0.9 · 3.8) = (7.4, 2.42)
    np.testing.assert_allclose(np.asarray(metrics["loss"])[~planned], ((4.2 - 7.4) ** 2 + (0.2 - 2.42) ** 2) / 2,
                               rtol=1e-5)
    # imagined: with the models after this update's model step, the unchanged targets (target_update=episode)
    i = int(np.flatnonzero(planned)[0])
    after = jax.tree.map(lambda x: x[i], new)
    target = imagine(mb)(after._replace(ac=state.ac), batch, jax.random.split(keys[i])[1])[2]
    q = mb.ac.q(state.ac.critic, batch.obs, batch.action)
    np.testing.assert_allclose(metrics["loss"][i], jnp.mean((q - target) ** 2), rtol=1e-5)
    assert mb.agent.plan is None  # no separate planning update (model_based.plan_every is 0: test_model_based)


def test_state_model_with_its_own_layers_and_activation():
    cfg = algo_cfg("onestep", hidden=8, layers=1, activation="sigmoid", model_layers=2, model_activation="relu")
    state = jax.eval_shape(model_based.build(Point.spec, cfg).agent.init, jax.random.PRNGKey(0))
    model = state.model["params"]
    assert sorted(model) == ["Dense_0", "Dense_1", "Dense_2"]  # two hidden layers, then the head
    assert model["Dense_1"]["kernel"].shape == (8, 8) and model["Dense_2"]["kernel"].shape == (8, 2)
    assert sorted(state.reward["params"]) == ["Dense_0", "Dense_1"]  # the shared `layers` elsewhere


# ------------------------------------------------------------------ envs


def test_time_limit_option_removes_or_sets_the_limit():
    env, params = envs.make("cartpole", time_limit=0)
    assert env.spec.max_episode_steps == envs.NO_TIME_LIMIT
    assert envs.make("cartpole", time_limit=7)[0].spec.max_episode_steps == 7
    assert envs.make("cartpole")[0].spec.max_episode_steps == 500
    with pytest.raises(ValueError, match="env=cartpole takes no option terminal_reward"):
        envs.make("cartpole", terminal_reward="awake")


def test_sparse_cartpole_pays_one_at_the_time_limit_only():
    env, params = envs.make("sparse_cartpole", time_limit=20)

    def run(policy, n):
        def body(carry, key):
            obs, state = carry
            obs, state, reward, term, trunc, _ = env.step(key, state, policy(obs), params)
            return (obs, state), (reward, term, trunc)
        return jax.lax.scan(body, env.reset(jax.random.PRNGKey(0), params), jax.random.split(jax.random.PRNGKey(1), n))[1]

    balance = lambda o: (o[2] + 0.3 * o[3] + 0.02 * o[0] + 0.05 * o[1] > 0).astype(jnp.int32)  # noqa: E731
    (reward, term, trunc), (left_reward, left_term, _) = jax.jit(
        lambda: (run(balance, 40), run(lambda o: jnp.int32(0), 15)))()  # always left: falls within 15 steps
    assert np.flatnonzero(trunc).tolist() == [19, 39] and not term.any()
    np.testing.assert_array_equal(reward, trunc.astype(np.float32))  # 1 at the limit, 0 elsewhere
    assert left_term.any() and float(left_reward.sum()) == 0.0  # failing pays nothing, the failing step included


def test_sparse_lunar_lander_terminal_reward_as_the_code_computes_it():
    """The ±1 on termination with the lander's dynamics stubbed: flying, crashed, at rest."""
    from possjax.envs.lunar_lander import SparseLunarLander

    obs = f32(0.3, 0.4, -0.1, 0.2, 0.0, 0.0, 0.0, 0.0)  # shaping: -0.04 · 0.5 - 0.02 · 0.3 = -0.026
    for terminal, crash, rest in (("rest", -1.0, 1.0), ("awake", 1.0, -1.0)):
        env = SparseLunarLander(terminal)
        for crashed, asleep, expected in ((False, False, -0.026), (True, False, crash), (False, True, rest)):
            env._dynamics = lambda *_, c=crashed, a=asleep: (obs, None, 0.0, 0.0, jnp.bool_(c), jnp.bool_(a))
            _, _, reward, terminated = env.step_env(None, None, 0, None)
            assert float(reward) == pytest.approx(expected) and bool(terminated) == (crashed or asleep)
    with pytest.raises(ValueError, match="env.terminal_reward must be one of rest, awake"):
        envs.make("sparse_lunar_lander", terminal_reward="landed")
