"""Possibilistic Q-ensembles: DQN equivalence, possibility updates, action rules, targets, the loop.

Compiles are few: each agent function is jitted once per config and reused across steps.
"""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax import ConfigError, compose_config, train
from possjax import agents
from possjax.agents import dqn, ensemble
from possjax.hyper import as_dict, typed
from possjax.networks import q_network
from possjax.validation import check_values
from possjax.types import Transition

SPEC = envs.make("cartpole")[0].spec
ALPHA = 0.9


def algo_cfg(name, **changes):
    """The plain dict `make` takes: algo `name`'s config dataclass with `changes`."""
    return as_dict(agents.config_class(name), **changes)


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]


def random_batch(key, size=64):
    k = jax.random.split(key, 5)
    return Transition(
        obs=jax.random.normal(k[0], (size, *SPEC.obs_shape)),
        action=jax.random.randint(k[1], (size,), 0, SPEC.num_actions),
        reward=jnp.ones((size,)),
        next_obs=jax.random.normal(k[2], (size, *SPEC.obs_shape)),
        terminated=jax.random.uniform(k[3], (size,)) < 0.1,
        truncated=jax.random.uniform(k[4], (size,)) < 0.05,
    )


def test_defaults_are_the_thesis_variant():
    ens = algo_cfg("ensemble")
    assert (ens["size"], ens["target"], ens["possibility_update"], ens["action_selection"], ens["alpha"]) == (
        5, "conservative", "ema", "mev", ALPHA)


def test_size_one_is_dqn():
    """Same key, same hyperparameters: the same init (bit for bit), the same actions, the same parameter updates.

    The updates agree to float rounding, not bit for bit: the two programs are fused differently by XLA,
    which reorders a few float ops (1-ulp differences in Adam's step appear after a couple of updates).
    Over 8 updates they stay within a few ulp, and every action is identical.
    """
    base = algo_cfg("dqn")
    d = dqn.make(SPEC, base)
    e = ensemble.make(SPEC, algo_cfg("ensemble", **{k: v for k, v in base.items() if k != "name"}, size=1,
                                     possibility_update="none", action_selection="mev", target="independent"))
    key = jax.random.PRNGKey(3)
    sd, se = jax.jit(d.init)(key), jax.jit(e.init)(key)
    single = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
    chex.assert_trees_all_equal(sd.params, single(se.params), strict=True)

    acts = {name: jax.jit(jax.vmap(agent.act, in_axes=(None, 0, 0, None)), static_argnums=3)
            for name, agent in (("dqn", d), ("ens", e))}
    upd_d, upd_e = jax.jit(d.update), jax.jit(e.update)
    for step in range(8):
        k_obs, k_act, k_batch, k_update = jax.random.split(jax.random.fold_in(key, step), 4)
        obs = jax.random.normal(k_obs, (128, *SPEC.obs_shape))
        keys = jax.random.split(k_act, 128)
        for explore in (False, True):
            np.testing.assert_array_equal(acts["dqn"](sd, obs, keys, explore), acts["ens"](se, obs, keys, explore))
        batch = random_batch(k_batch)
        sd, md = upd_d(sd, batch, k_update)
        se, me = upd_e(se, batch, k_update)
        np.testing.assert_allclose(md["loss"], me["loss"], rtol=1e-6)
        for tree_d, tree_e in ((sd.params, se.params), (sd.target_params, se.target_params)):
            chex.assert_trees_all_close(tree_d, single(tree_e), rtol=1e-5, atol=1e-8)
    assert float(me["disagreement"]) == 0.0 and np.all(np.asarray(me["weight"]) == 1.0)
    # The params did move (the comparison was not of two frozen networks).
    assert not np.array_equal(leaves(sd.params)[0], leaves(jax.jit(d.init)(key).params)[0])


def test_ensemble_q_is_each_member_s_own_network():
    cfg = algo_cfg("ensemble", layers=2, hidden=16, size=4)
    net = q_network(typed(ensemble.CONFIGS, cfg), SPEC.num_actions, SPEC)
    params = jax.vmap(lambda k: net.init(k, jnp.zeros(SPEC.obs_shape)))(jax.random.split(jax.random.PRNGKey(0), 4))
    member = lambda i: jax.tree.map(lambda p: p[i], params)  # noqa: E731
    x = jax.random.normal(jax.random.PRNGKey(1), (9, *SPEC.obs_shape))
    reference = np.stack([net.apply(member(i), x) for i in range(4)], axis=1)
    q = ensemble.ensemble_q(net, params, x)
    assert q.shape == (9, 4, SPEC.num_actions)
    np.testing.assert_allclose(q, reference, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ensemble.ensemble_q(net, params, x[0]), reference[0], rtol=1e-5, atol=1e-6)
    # ... and each member's gradient is that of its own network alone.
    weights = jax.random.normal(jax.random.PRNGKey(2), reference.shape)
    grads = jax.grad(lambda p: (ensemble.ensemble_q(net, p, x) * weights).sum())(params)
    for i in range(4):
        own = jax.grad(lambda p: (net.apply(p, x) * weights[:, i]).sum())(member(i))
        chex.assert_trees_all_close(jax.tree.map(lambda g: g[i], grads), own, rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------- possibilities

CONSTANT_Q = np.array([0.0, 1.0, 2.0, 3.0, 100.0], np.float32)  # member i predicts Q_i(s, a) = c_i everywhere
LOSSES = CONSTANT_Q.astype(np.float64) ** 2  # against target 0: L = [0, 1, 4, 9, 1e4]


def constant_members(state):
    """Head kernel 0 and head bias c_i: member i's Q is the constant c_i, its loss on target 0 is c_i²."""
    params = jax.tree.map(lambda x: x, state.params)
    head = params["params"]["Dense_1"]
    head["kernel"] = jnp.zeros_like(head["kernel"])
    head["bias"] = jnp.broadcast_to(jnp.asarray(CONSTANT_Q)[:, None], head["bias"].shape)
    return state._replace(params=params, target_params=params)


@pytest.fixture(scope="module")
def terminal_batch():
    batch = random_batch(jax.random.PRNGKey(5))
    return batch._replace(reward=jnp.zeros_like(batch.reward), terminated=jnp.ones_like(batch.terminated))


@pytest.mark.parametrize("rule", ["bayes", "ema", "none"])
def test_possibility_update_after_one_lopsided_batch(rule, terminal_batch):
    """Member 0's loss is far lower (0 against up to 1e4): it gets weight 1, the others fall (by ≤ α with ema)."""
    agent = ensemble.make(SPEC, algo_cfg("ensemble", possibility_update=rule))
    state = constant_members(agent.init(jax.random.PRNGKey(0)))
    update = jax.jit(agent.update)

    expected = {"bayes": np.exp(-LOSSES), "ema": np.maximum(ALPHA, np.exp(-LOSSES)), "none": np.ones(5)}[rule]
    new, metrics = update(state, terminal_batch, jax.random.PRNGKey(1))
    weight = np.asarray(metrics["weight"])
    np.testing.assert_allclose(metrics["loss"], LOSSES.mean(), rtol=1e-6)
    np.testing.assert_allclose(weight, expected, rtol=1e-6, atol=0)
    np.testing.assert_allclose(weight, np.exp(np.asarray(new.log_p)), rtol=1e-6)
    assert weight[0] == 1.0 and weight.max() == 1.0 and np.all(np.isfinite(np.asarray(new.log_p)))
    np.testing.assert_allclose(metrics["weight_mean"], expected.mean(), rtol=1e-6)
    np.testing.assert_allclose(metrics["disagreement"], CONSTANT_Q.std(), rtol=1e-5)  # population std across members
    if rule == "bayes":
        assert weight[4] == 0.0  # exp(-1e4) underflows; its log stays finite
    if rule != "none":
        assert np.all(weight[1:] < 1.0)

    # From a prior in which member 0 is only half possible, it still ends at 1; EMA floors the others at α·p_old.
    prior = np.log(np.array([0.5, 1, 1, 1, 1], np.float32))
    new, metrics = update(state._replace(log_p=jnp.asarray(prior)), terminal_batch, jax.random.PRNGKey(1))
    bayes = np.exp(prior - LOSSES - (prior - LOSSES).max())
    expected = {"bayes": bayes, "ema": np.maximum(ALPHA * np.exp(prior), bayes), "none": np.ones(5)}[rule]
    np.testing.assert_allclose(metrics["weight"], expected, rtol=1e-5)
    assert float(np.max(metrics["weight"])) == 1.0


def test_log_weights_stay_finite_over_many_huge_losses():
    """Thousands of updates with losses of order 1e4: no NaN/inf in log p, max weight exactly 1."""
    losses = jnp.asarray([3e4, 1e4, 2e4, 5e4, 1e4 + 1.0], jnp.float32)

    @jax.jit
    def run(log_p):
        def body(log_p, _):
            bayes = ensemble.update_log_possibility(log_p["bayes"], losses, "bayes", ALPHA)
            ema = ensemble.update_log_possibility(log_p["ema"], losses, "ema", ALPHA)
            return {"bayes": bayes, "ema": ema}, None
        return jax.lax.scan(body, log_p, None, length=3000)[0]

    out = run({"bayes": jnp.zeros(5), "ema": jnp.zeros(5)})
    for rule in ("bayes", "ema"):
        log_p = np.asarray(out[rule])
        assert np.all(np.isfinite(log_p)) and log_p.max() == 0.0 and log_p[1] == 0.0, rule
        np.testing.assert_array_equal(np.exp(log_p)[[0, 2, 3, 4]], 0.0)
    np.testing.assert_allclose(out["ema"][0], 3000 * math.log(ALPHA), rtol=1e-4)  # fell by exactly α per update
    assert np.all(np.asarray(out["bayes"]) >= ensemble.LOG_P_MIN)


# ------------------------------------------------------------------- action rules and targets


def test_vote_and_mev_on_hand_built_cases():
    vote = lambda q, p: int(ensemble.greedy_action(jnp.asarray(q, jnp.float32), jnp.asarray(p, jnp.float32), "vote"))  # noqa: E731
    mev = lambda q, p: int(ensemble.greedy_action(jnp.asarray(q, jnp.float32), jnp.asarray(p, jnp.float32), "mev"))  # noqa: E731
    q = [[9.0, 0.0, 1.0],  # votes 0
         [0.0, 1.0, 2.0],  # votes 2
         [0.0, 1.0, 2.0]]  # votes 2
    assert vote(q, [1.0, 1.0, 1.0]) == 2  # plain majority
    assert vote(q, [1.0, 0.3, 0.3]) == 0  # weighted: 1.0 for action 0 beats 0.6 for action 2
    assert vote(q, [1.0, 0.5, 0.5]) == 0  # tie 1.0 : 1.0 between actions 0 and 2 -> the lowest index
    assert vote([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [1.0, 1.0]) == 1  # tie between 1 and 2 -> 1
    assert vote([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [0.0, 1.0]) == 2  # an impossible member has no vote
    # vote ignores magnitudes; mev does not: argmax_a max_i p_i Q_i(s, a)
    q2 = [[1.0, 2.0], [3.0, 0.0]]
    assert mev(q2, [1.0, 1.0]) == 0  # max_i Q_i = [3, 2]
    assert mev(q2, [1.0, 0.5]) == 1  # max_i p_i Q_i = [1.5, 2]
    assert vote(q2, [1.0, 0.5]) == 1 and vote(q2, [0.5, 1.0]) == 0


def test_conservative_and_independent_targets_on_hand_built_case():
    next_q = jnp.asarray([[[1.0, 5.0], [3.0, 2.0], [2.0, 4.0]],     # s'_1: members 1-3, actions 0-1
                          [[7.0, 7.0], [8.0, 9.0], [6.0, 1.0]]])    # s'_2 (terminal)
    reward, terminated, gamma = jnp.asarray([1.0, -1.0]), jnp.asarray([False, True]), 0.5
    conservative = ensemble.ensemble_target(next_q, reward, terminated, gamma, "conservative")
    # r + γ max_a' min_j Q_j⁻(s', a'): min_j = [1, 2] -> max 2 (min_j max_a' would give 3); terminal: just r.
    np.testing.assert_allclose(conservative, [[1.0 + 0.5 * 2.0], [-1.0]])
    independent = ensemble.ensemble_target(next_q, reward, terminated, gamma, "independent")
    np.testing.assert_allclose(independent, [[1.0 + 0.5 * 5.0, 1.0 + 0.5 * 3.0, 1.0 + 0.5 * 4.0], [-1.0] * 3])


@pytest.mark.parametrize("change, message", [
    ({"target": "optimistic"}, r"algo.target must be one of independent, conservative"),
    ({"possibility_update": "kalman"}, r"algo.possibility_update must be one of bayes, ema, none"),
    ({"action_selection": "softmax"}, r"algo.action_selection must be one of mev, vote"),
])
def test_bad_config_is_refused(change, message):
    (key, value), = change.items()
    with pytest.raises(ConfigError, match=message):
        check_values(compose_config(["algo=ensemble", f"algo.{key}={value}"]))


# ------------------------------------------------------------------- the training loop


def test_runs_in_the_training_loop(tmp_path):
    cfg = compose_config(["env=cartpole", "algo=ensemble", "total_steps=2000", "log_every=1000", "eval_every=2000",
                          "eval_episodes=2", "algo.learning_starts=1000", "algo.buffer_size=5000",
                          "algo.batch_size=64"])
    result = train(jax.random.PRNGKey(0), cfg, tmp_path / "run", progress=False)
    u = result.updates
    for name in ("loss", "weight_mean", "disagreement", *(f"weight_{i}" for i in range(5))):
        assert name in u and np.all(np.isfinite(u[name])), name
    weights = np.stack([u[f"weight_{i}"] for i in range(5)], axis=-1)
    assert np.all(weights <= 1.0) and np.all(weights > 0.0) and np.all(u["disagreement"] > 0)
    assert result.state.agent.log_p.shape == (3, 5)
    np.testing.assert_array_equal(result.state.agent.log_p.max(axis=-1), 0.0)
    header = (tmp_path / "run" / "updates.csv").read_text().splitlines()[0].split(",")
    assert {"weight_0", "weight_4", "weight_mean", "disagreement"} <= set(header)
