"""Beyond the thesis (issue 15): the ensemble of mean–variance networks, count-scaled variance,
resampling impossible members, and the true maximum expected value; each against brute force or a
closed form, plus one learning test."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from omegaconf import OmegaConf

from possjax import envs
from possjax import ConfigError, compose_config, train
from possjax.agents import mv_ensemble
from possjax.hyper import typed
from possjax.networks import q_network
from possjax.types import Transition
from possjax.validation import check_values

SPEC = envs.make("cartpole")[0].spec
GRID = np.linspace(-30.0, 30.0, 600_001)  # step 1e-4


def algo_cfg(name, *overrides):
    return OmegaConf.to_container(compose_config([f"algo={name}", *overrides]).algo, resolve=True)


def gaussian(q, mu, sigma):
    return np.exp(-((q - mu) ** 2) / (2 * sigma**2))


# ------------------------------------------------------------ 1. ensemble of mean–variance networks


@pytest.mark.parametrize("mu, var, mu_tgt, var_tgt", [(0.0, 1.0, 2.0, 0.25), (3.0, 0.01, -1.0, 4.0), (1.0, 2.0, 1.0, 2.0)])
def test_member_likelihood_is_the_height_of_the_intersection(mu, var, mu_tgt, var_tgt):
    height = np.max(np.minimum(gaussian(GRID, mu, np.sqrt(var)), gaussian(GRID, mu_tgt, np.sqrt(var_tgt))))
    loss = float(mv_ensemble.consistency_loss(mu, var, mu_tgt, var_tgt))
    np.testing.assert_allclose(np.exp(-loss), height, rtol=1e-4, atol=1e-6)


def test_action_rule_rewards_disagreement_not_aleatoric_variance_and_is_shift_invariant():
    mu = jnp.array([[1.0, 0.0, 0.5], [1.0, 2.0, 0.5], [1.0, 1.0, 0.5]])  # [N=3, A=3]
    p = jnp.array([1.0, 0.5, 0.25])
    w = np.asarray(p) / np.sum(p)
    m = w @ np.asarray(mu)
    d = np.sqrt(w @ (np.asarray(mu) - m) ** 2)
    np.testing.assert_allclose(mv_ensemble.action_scores(mu, p, "disagreement", 2.0), m + 2.0 * d, rtol=1e-6)
    np.testing.assert_allclose(mv_ensemble.action_scores(mu, p, "mean", 2.0), m, rtol=1e-6)
    np.testing.assert_allclose(mv_ensemble.action_scores(mu - 100.0, p, "disagreement", 2.0), m + 2.0 * d - 100.0,
                               rtol=1e-5)
    # Action 0: all members agree on 1; action 1: they disagree around a lower weighted mean.
    assert int(jnp.argmax(mv_ensemble.action_scores(mu, p, "mean", 0.0))) == 0
    assert int(jnp.argmax(mv_ensemble.action_scores(mu, p, "disagreement", 2.0))) == 1
    # An impossible member neither moves the value nor adds to the bonus.
    p0 = jnp.array([1.0, 0.0, 1.0])
    np.testing.assert_allclose(mv_ensemble.action_scores(mu, p0, "disagreement", 2.0),
                               mv_ensemble.action_scores(mu[::2], p0[::2], "disagreement", 2.0), rtol=1e-6)
    # The agent acts on the means only: a member's σ (aleatoric) never enters the rule.
    cfg = algo_cfg("mv_ensemble", "algo.epsilon=0")
    agent = mv_ensemble.make(SPEC, cfg)
    state = agent.init(jax.random.PRNGKey(0))
    obs = jnp.ones(SPEC.obs_shape)
    kernel = state.params["params"]["Dense_1"]["kernel"]  # [N, hidden, 2A]; the last A outputs are log σ²
    noisy = state._replace(params={"params": {**state.params["params"], "Dense_1": {
        **state.params["params"]["Dense_1"], "kernel": kernel.at[..., SPEC.num_actions:].mul(50.0)}}})
    assert int(agent.act(state, obs, jax.random.PRNGKey(1), False)) == int(agent.act(noisy, obs, jax.random.PRNGKey(1), False))


def test_targets_independent_and_conservative_on_a_hand_built_case():
    next_mu = jnp.array([[[1.0, 3.0], [2.0, 0.0]]])  # [B=1, N=2, A=2]
    next_log_var = jnp.log(jnp.array([[[0.5, 2.0], [1.0, 4.0]]]))
    reward, terminated, g = jnp.array([1.0]), jnp.array([False]), 0.5
    mu_i, var_i = mv_ensemble.member_targets(next_mu, next_log_var, reward, terminated, g, 1e-2, "independent")
    np.testing.assert_allclose(mu_i, [[1 + g * 3.0, 1 + g * 2.0]])
    np.testing.assert_allclose(var_i, [[g**2 * 2.0, g**2 * 1.0]], rtol=1e-6)
    # min_j μ_j = [1, 0] -> a' = 0 for both, μ_tgt = 1 + g·1; each member's own σ² at a'.
    mu_c, var_c = mv_ensemble.member_targets(next_mu, next_log_var, reward, terminated, g, 1e-2, "conservative")
    np.testing.assert_allclose(mu_c, [[1 + g * 1.0]])
    np.testing.assert_allclose(var_c, [[g**2 * 0.5, g**2 * 1.0]], rtol=1e-6)
    _, var_t = mv_ensemble.member_targets(next_mu, next_log_var, reward, jnp.array([True]), g, 1e-2, "independent")
    np.testing.assert_allclose(var_t, [[1e-2, 1e-2]])  # nothing left past termination: the floor


def test_a_member_far_from_the_targets_loses_possibility():
    cfg = algo_cfg("mv_ensemble", "algo.possibility_update=bayes", "algo.size=3")
    agent = mv_ensemble.make(SPEC, cfg)
    state = agent.init(jax.random.PRNGKey(0))
    # Member 2's mean head is shifted far away by its output bias.
    bias = state.params["params"]["Dense_1"]["bias"]
    params = {"params": {**state.params["params"], "Dense_1": {**state.params["params"]["Dense_1"],
                                                                "bias": bias.at[2, :SPEC.num_actions].add(50.0)}}}
    state = state._replace(params=params)
    k = jax.random.split(jax.random.PRNGKey(1), 3)
    batch = Transition(obs=jax.random.normal(k[0], (32, 4)), action=jax.random.randint(k[1], (32,), 0, 2),
                       reward=jnp.ones(32), next_obs=jax.random.normal(k[2], (32, 4)),
                       terminated=jnp.ones(32, bool), truncated=jnp.zeros(32, bool))
    new, metrics = jax.jit(agent.update)(state, batch, jax.random.PRNGKey(2))
    weight = np.exp(np.asarray(new.log_p))
    assert weight.max() == 1.0 and weight[2] < 1e-3 and weight[:2].min() > 0.1
    assert {"loss", "weight_mean", "disagreement", "aleatoric"} <= set(metrics)


@pytest.mark.parametrize("change, message", [
    ("algo.target=pessimistic", "target must be one of independent, conservative"),
    ("algo.action_selection=mev", "action_selection must be one of disagreement, mean"),
    ("algo.loss=mse", "loss must be one of kl, w2"),
])
def test_mv_ensemble_bad_options(change, message):
    with pytest.raises(ConfigError, match=message):
        check_values(compose_config(["algo=mv_ensemble", change]))


def test_mv_ensemble_learns_cartpole():
    """6,000 steps on CartPole, one seed: it beats a random policy (about 22 per episode) by far."""
    cfg = compose_config(["env=cartpole", "algo=mv_ensemble", "total_steps=6000", "num_seeds=1", "log_every=2000",
                          "eval_every=0", "algo.learning_starts=500"])
    result = train(jax.random.PRNGKey(0), cfg, None, progress=False)
    final = np.asarray(result.summary["mean_return_last_20_episodes"])
    assert final.min() > 60, final
    u = result.updates
    assert np.all(np.isfinite(u["loss"])) and np.all(u["disagreement"] > 0) and np.all(u["aleatoric"] > 0)


@pytest.mark.parametrize("overrides", [
    ["algo=pdqn", "algo.variance_scaling=count"],
    ["algo=ensemble", "algo.resample_below=0.01", "algo.resample_patience=10"],
    ["algo=pdqn", "algo.action_selection=mev_sup"],
], ids=["count_scaled_variance", "resampling", "mev_sup"])
def test_each_option_learns_cartpole(overrides):
    """The same bar as mv_ensemble's: 6,000 steps, one seed, far above a random policy (about 22)."""
    cfg = compose_config(["env=cartpole", *overrides, "total_steps=6000", "num_seeds=1", "log_every=2000",
                          "eval_every=0", "algo.learning_starts=500"])
    result = train(jax.random.PRNGKey(0), cfg, None, progress=False)
    final = np.asarray(result.summary["mean_return_last_20_episodes"])
    assert final.min() > 60, final

# ------------------------------------------------------------------------- 2. count-scaled variance


def test_pseudo_counts_match_a_brute_force_histogram():
    from possjax import counts

    bits, obs = 5, np.asarray(jax.random.normal(jax.random.PRNGKey(0), (200, 4)))
    proj = counts.projection(4, bits)
    assert proj.shape == (4, bits) and np.array_equal(proj, counts.projection(4, bits))  # fixed, not per run
    signs = (obs @ np.asarray(proj)) > 0
    expected_bucket = (signs * (2 ** np.arange(bits))).sum(-1)
    np.testing.assert_array_equal(counts.bucket(proj, jnp.asarray(obs)), expected_bucket)
    action = np.arange(200) % 2
    table = counts.add(counts.table(bits, 2), proj, jnp.asarray(obs), jnp.asarray(action), 0.5)
    hist = np.zeros((2**bits, 2))
    np.add.at(hist, (expected_bucket, action), 0.5)
    np.testing.assert_allclose(table, hist)
    np.testing.assert_allclose(counts.lookup(table, proj, jnp.asarray(obs), jnp.asarray(action)),
                               hist[expected_bucket, action])
    # The same observation scaled keeps its bucket (SimHash is a direction hash); the table size is fixed.
    np.testing.assert_array_equal(counts.bucket(proj, jnp.asarray(3 * obs)), expected_bucket)
    assert table.shape == (32, 2)


def test_count_scaled_target_variance_is_sigma2_over_one_plus_visits():
    """A batch of one repeated (s, a): after k updates N̂ = k · train_every, and the KL loss uses the target
    variance max(γ²σ²⁻(s', a') / (1 + N̂), floor), recomputed here by hand from the target heads."""
    from possjax.agents import dqn, pdqn

    cfg = algo_cfg("pdqn", "algo.variance_scaling=count", "algo.batch_size=16", "algo.var_floor=1e-6")
    agent, net = pdqn.make(SPEC, cfg), q_network(typed(pdqn.CONFIGS, cfg), 2 * SPEC.num_actions, SPEC)
    state = agent.init(jax.random.PRNGKey(0))
    assert isinstance(state, pdqn.CountedState)
    assert isinstance(pdqn.make(SPEC, algo_cfg("pdqn")).init(jax.random.PRNGKey(0)), dqn.DQNState)  # none: as before
    obs, next_obs = jnp.full((16, 4), 0.1), jnp.full((16, 4), 0.2)
    batch = Transition(obs=obs, action=jnp.ones(16, jnp.int32), reward=jnp.ones(16), next_obs=next_obs,
                       terminated=jnp.zeros(16, bool), truncated=jnp.zeros(16, bool))
    update = jax.jit(agent.update)
    g, every = cfg["gamma"], cfg["train_every"]
    for k in range(1, 4):
        mu, log_var = pdqn.split_heads(net.apply(state.params, obs[0]), 2)
        next_mu, next_log_var = pdqn.split_heads(net.apply(state.target_params, next_obs[0]), 2)
        a_next = int(jnp.argmax(next_mu))
        var_tgt = max(g**2 * float(jnp.exp(next_log_var[a_next])) / (1 + k * every), 1e-6)
        expected = float(pdqn.kl_loss(mu[1], jnp.exp(log_var[1]), 1 + g * next_mu[a_next], var_tgt))
        state, metrics = update(state, batch, jax.random.PRNGKey(k))
        assert float(state.counts.sum()) == pytest.approx(k * every)
        np.testing.assert_allclose(float(metrics["loss"]), expected, rtol=1e-4)


def test_mv_ensemble_counts_scale_each_member_target():
    cfg = algo_cfg("mv_ensemble", "algo.variance_scaling=count")
    agent = mv_ensemble.make(SPEC, cfg)
    state = agent.init(jax.random.PRNGKey(0))
    batch = Transition(obs=jnp.ones((8, 4)), action=jnp.zeros(8, jnp.int32), reward=jnp.ones(8),
                       next_obs=jnp.ones((8, 4)), terminated=jnp.zeros(8, bool), truncated=jnp.zeros(8, bool))
    state, _ = jax.jit(agent.update)(state, batch, jax.random.PRNGKey(1))
    # each sample weighs train_every / batch_size; all 8 share one (bucket, action)
    total = 8 * cfg["train_every"] / cfg["batch_size"]
    assert float(state.counts.sum()) == pytest.approx(total) and float(state.counts.max()) == pytest.approx(total)
    next_mu = jnp.zeros((2, 3, 2))
    next_log_var = jnp.zeros((2, 3, 2))  # σ²⁻ = 1 everywhere
    _, var = mv_ensemble.member_targets(next_mu, next_log_var, jnp.ones(2), jnp.zeros(2, bool), 0.5, 1e-6,
                                        "independent", jnp.array([1.0, 0.1]))
    np.testing.assert_allclose(var, [[0.25] * 3, [0.025] * 3], rtol=1e-6)


def test_atomic_count_scaled_kernel_width_against_the_plain_update():
    from possjax import possibility as poss
    from possjax.agents import atomic

    spec = envs.make("two_state")[0].spec
    cfg = algo_cfg("atomic", "algo.sigma_scaling=count")
    parts = atomic.build(spec, cfg)
    state = parts.init_with(jax.random.PRNGKey(0))
    s_obs, next_obs = jax.nn.one_hot(0, spec.obs_shape[0]), jax.nn.one_hot(1, spec.obs_shape[0])
    tr = Transition(obs=s_obs[None], action=jnp.array([1]), reward=jnp.array([1.0]), next_obs=next_obs[None],
                    terminated=jnp.array([False]), truncated=jnp.array([False]))
    p = np.ones((spec.obs_shape[0], spec.num_actions, cfg["atoms"]), np.float32)
    update = jax.jit(parts.agent.update)
    for n in range(4):
        state, _ = update(state, tr, jax.random.PRNGKey(n))
        a_star = int(jnp.argmax(poss.atomic_mev(parts.atoms, p[1])))
        p[0, 1] = poss.atomic_bellman_update(p[0, 1], p[1, a_star], parts.atoms, 1.0, cfg["gamma"],
                                             cfg["sigma"] / np.sqrt(1 + n), cfg["alpha"])
        np.testing.assert_allclose(state.p, p, rtol=1e-5, atol=1e-6)
    assert float(state.counts[0, 1]) == 4 and float(state.counts.sum()) == 4
    assert atomic.build(spec, algo_cfg("atomic")).init_with(jax.random.PRNGKey(0)).counts is None


# ---------------------------------------------------------------- 3. resampling impossible members


def test_resample_members_by_hand():
    from possjax.agents import ensemble

    params = {"w": jnp.arange(12.0).reshape(3, 4), "b": jnp.array([1.0, 2.0, 3.0])}
    members = {"params": params, "target_params": jax.tree.map(lambda x: -x, params),
               "opt_state": ({"mu": jnp.array([[1.0], [2.0], [3.0]])}, jnp.array(7))}  # a scalar leaf is shared
    log_p = jnp.log(jnp.array([0.05, 1.0, 0.5]))  # member 0 below θ = 0.1, member 1 the best
    state = ensemble.Resampling(jnp.zeros(3, jnp.int32), jnp.zeros((), jnp.int32))
    for step in range(3):
        out, new_log_p, state, fired = ensemble.resample_members(jax.random.PRNGKey(step), members, log_p, state,
                                                                 0.1, 3, 0.0)
        if step < 2:  # below θ for 1, then 2 updates: not yet
            assert not fired.any() and state.below.tolist() == [step + 1, 0, 0]
            np.testing.assert_array_equal(new_log_p, log_p)
    assert fired.tolist() == [True, False, False] and int(state.count) == 1 and state.below.tolist() == [0, 0, 0]
    np.testing.assert_allclose(np.exp(new_log_p), [1.0, 1.0, 0.5], rtol=1e-6)
    np.testing.assert_array_equal(out["params"]["w"], params["w"].at[0].set(params["w"][1]))  # noise 0: a copy
    np.testing.assert_array_equal(out["target_params"]["b"], [2.0, -2.0, -3.0])  # target = the new params
    np.testing.assert_array_equal(out["opt_state"][0]["mu"], [[2.0], [2.0], [3.0]])
    assert int(out["opt_state"][1]) == 7
    # With noise: the copy is the best member plus noise of `noise` × the leaf's RMS.
    big = {"w": jnp.stack([jnp.zeros(20000), jnp.full(20000, 2.0)])}
    out, *_ = ensemble.resample_members(jax.random.PRNGKey(0), {"params": big, "target_params": big, "opt_state": ()},
                                        jnp.log(jnp.array([1e-3, 1.0])), ensemble.Resampling(jnp.array([4, 0]), jnp.array(0)),
                                        0.1, 5, 0.1)
    diff = np.asarray(out["params"]["w"][0]) - 2.0
    assert abs(diff.mean()) < 0.01 and diff.std() == pytest.approx(0.2, rel=0.05)
    np.testing.assert_array_equal(out["params"]["w"][1], 2.0)


@pytest.mark.parametrize("algo", ["ensemble", "mv_ensemble"])
def test_an_impossible_member_is_resampled_in_the_agent(algo):
    cfg = algo_cfg(algo, "algo.possibility_update=bayes", "algo.size=3", "algo.resample_below=0.01",
                   "algo.resample_patience=2", "algo.resample_noise=0.0", "algo.tau=1.0")
    agent = __import__(f"possjax.agents.{algo}", fromlist=["make"]).make(SPEC, cfg)
    state = agent.init(jax.random.PRNGKey(0))
    bias = state.params["params"]["Dense_1"]["bias"]
    params = {"params": {**state.params["params"], "Dense_1": {**state.params["params"]["Dense_1"],
                                                                "bias": bias.at[2, :SPEC.num_actions].add(50.0)}}}
    state = state._replace(params=params, target_params=params)
    batch = Transition(obs=jnp.ones((16, 4)), action=jnp.zeros(16, jnp.int32), reward=jnp.ones(16),
                       next_obs=jnp.ones((16, 4)), terminated=jnp.ones(16, bool), truncated=jnp.zeros(16, bool))
    update = jax.jit(agent.update)
    state, m1 = update(state, batch, jax.random.PRNGKey(1))
    assert float(m1["resamples"]) == 0 and float(m1["members_alive"]) == 2 and int(state.resampling.below[2]) == 1
    state, m2 = update(state, batch, jax.random.PRNGKey(2))
    assert float(m2["resamples"]) == 1 and float(m2["members_alive"]) == 3 and float(state.log_p[2]) == 0.0
    best = int(np.argmax(np.asarray(m1["weight"])))
    for leaf in jax.tree.leaves(state.params):
        np.testing.assert_array_equal(leaf[2], leaf[best])


# ------------------------------------------------------------------ 4. the true maximum expected value

CASES = [(0.0, 1.0), (0.8, 0.1), (-2.0, 0.5), (-5.0, 3.0), (3.0, 2.0), (10.0, 0.3)]


@pytest.mark.parametrize("mu, sigma", CASES)
def test_mev_sup_is_the_supremum_and_mev_its_maximiser_on_a_grid(mu, sigma):
    from possjax.agents import pdqn

    g = GRID * gaussian(GRID, mu, sigma)
    log_var = jnp.log(jnp.float32(sigma**2))
    np.testing.assert_allclose(pdqn.action_scores(jnp.float32(mu), log_var, "mev_sup"), g.max(), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(pdqn.action_scores(jnp.float32(mu), log_var, "mev"), GRID[g.argmax()], atol=2e-4)


def test_the_rules_rank_the_issue_example_differently_and_only_relative_is_shift_invariant():
    from possjax.agents import pdqn

    mu, log_var = jnp.array([0.0, 0.8]), jnp.log(jnp.array([1.0, 0.01]))
    brute = [np.max(GRID * gaussian(GRID, 0.0, 1.0)), np.max(GRID * gaussian(GRID, 0.8, 0.1))]
    np.testing.assert_allclose(pdqn.action_scores(mu, log_var, "mev_sup"), brute, rtol=1e-4)
    np.testing.assert_allclose(brute, [0.61, 0.81], atol=0.01)
    assert int(jnp.argmax(pdqn.action_scores(mu, log_var, "mev"))) == 0  # q*: 1.00 against 0.81
    assert int(jnp.argmax(pdqn.action_scores(mu, log_var, "mev_sup"))) == 1  # q*f(q*): 0.61 against 0.81
    for shift in (-100.0, -3.0, 50.0):
        shifted = [int(jnp.argmax(pdqn.action_scores(mu + shift, log_var, r))) for r in ("mev", "mev_sup")]
        relative = pdqn.action_scores(mu + shift, log_var, "mev_sup_relative")
        np.testing.assert_allclose(relative, pdqn.action_scores(mu, log_var, "mev_sup_relative") + shift, rtol=1e-5)
        if shift == -100.0:
            assert shifted == [0, 0]  # far below 0 both rank by σ alone: the wide action wins
    # relative, by brute force: b + max_q (q - b) f(q), b = min_a μ
    mu3, sig3 = np.array([-4.0, -3.5, -6.0]), np.array([1.0, 0.2, 2.0])
    b = mu3.min()
    brute = [b + np.max((GRID - b) * gaussian(GRID, m, s)) for m, s in zip(mu3, sig3)]
    np.testing.assert_allclose(pdqn.action_scores(jnp.asarray(mu3), jnp.log(jnp.asarray(sig3**2)), "mev_sup_relative"),
                               brute, rtol=1e-4)
