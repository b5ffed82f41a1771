"""Bootstrapped DQN with randomized prior functions, as options of the ensemble agent (`algo=boot_dqn`).

Switched off (prior scale 0, every mask 1) it is today's ensemble bit for bit; the prior network is never
trained; a member whose masks are all 0 does not learn; the acting member is drawn ∝ p at each episode's
start; and the loop stores one mask per transition and calls `new_episode` exactly when an episode ends.
"""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np

from possjax import agents, envs
from possjax import buffer as replay
from possjax.agents import dqn, ensemble
from possjax.agents.base import Agent
from possjax.hyper import as_dict, typed
from possjax.networks import q_network
from possjax.programs import Loop
from possjax.types import Transition

SIZE = 6
ENV, ENV_PARAMS = envs.make("deep_sea", size=SIZE)
SPEC = ENV.spec
BATCH, MEMBERS = 16, 3


def algo_cfg(name="ensemble", **changes):
    small = dict(hidden=8, batch_size=BATCH, lr=0.05, **({} if name == "dqn" else {"size": MEMBERS}))
    return as_dict(agents.config_class(name), **{**small, **changes})


def batch(key, mask=None):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    obs = jax.random.randint(k1, (BATCH,), -1, SIZE * SIZE)
    return Transition(obs, jax.random.randint(k2, (BATCH,), 0, 2), jax.random.normal(k3, (BATCH,)),
                      (obs + 1) % (SIZE * SIZE), jax.random.bernoulli(k4, 0.2, (BATCH,)), jnp.zeros((BATCH,), bool),
                      mask)


def trained(cfg, masks, updates=4):
    """The agent state after `updates` updates on fixed batches (`masks`: each batch's [B, N], or None),
    and its greedy actions in every state."""
    agent = ensemble.make(SPEC, cfg)
    state = agent.init(jax.random.key(1))
    update = jax.jit(agent.update)
    for i in range(updates):
        state, _ = update(state, batch(jax.random.key(10 + i), None if masks is None else masks[i]),
                          jax.random.key(20 + i))
    greedy = jax.jit(lambda s, o: agent.act(s, o, jax.random.key(0), False))
    return state, [int(greedy(state, jnp.int32(o))) for o in range(SIZE * SIZE)]


def test_boot_dqn_is_the_ensemble_with_bsuites_settings():
    assert agents.get("boot_dqn") is ensemble
    bsuite = dict(size=20, prior_scale=5.0, hidden=50, layers=2, lr=1e-3, gamma=0.99, epsilon=0.0,
                  learning_starts=128, buffer_size=10000, train_every=1, mask_prob=None,
                  action_selection="thompson", target="independent", possibility_update="none")
    full = as_dict(agents.config_class("boot_dqn"))
    assert {k: full[k] for k in bsuite} == bsuite and full["batch_size"] == 128


def test_prior_zero_and_full_masks_is_todays_ensemble_bit_for_bit():
    ones = [jnp.ones((BATCH, MEMBERS), bool)] * 4
    for selection in ("mev", "vote"):
        plain, plain_actions = trained(algo_cfg(action_selection=selection, possibility_update="bayes"), None)
        off, off_actions = trained(algo_cfg(action_selection=selection, possibility_update="bayes",
                                            prior_scale=0.0, mask_prob=1.0), ones)
        chex.assert_trees_all_equal((plain.params, plain.target_params, plain.opt_state, plain.log_p),
                                    (off.params, off.target_params, off.opt_state, off.log_p))
        assert plain_actions == off_actions
        assert plain.prior is None and off.prior is not None


def test_the_prior_is_fixed_and_shapes_the_values():
    before = ensemble.make(SPEC, algo_cfg(prior_scale=3.0)).init(jax.random.key(1))
    after, actions = trained(algo_cfg(prior_scale=3.0), None)
    chex.assert_trees_all_equal(before.prior, after.prior)  # never trained
    # the members' own init is the one they have without a prior (the prior's keys are folded apart)
    chex.assert_trees_all_equal(before.params, ensemble.make(SPEC, algo_cfg()).init(jax.random.key(1)).params)
    # a large prior decides the greedy action: member-wise argmax of 1000 g_i + f_i is that of g_i
    big, _ = trained(algo_cfg(prior_scale=1000.0, action_selection="vote", possibility_update="none"), None, 0)
    net = q_network(typed(ensemble.CONFIGS, algo_cfg()), SPEC.num_actions, SPEC)
    obs = jnp.arange(SIZE * SIZE)
    q = ensemble.ensemble_q(net, big.params, obs) + 1000.0 * ensemble.ensemble_q(net, big.prior, obs)
    prior_greedy = ensemble.ensemble_q(net, big.prior, obs).argmax(-1)
    np.testing.assert_array_equal(q.argmax(-1), prior_greedy)
    assert len(set(actions)) == 2  # the trained agent does not act the same everywhere


def test_a_member_with_every_mask_zero_does_not_learn():
    masks = [jnp.ones((BATCH, MEMBERS), bool).at[:, 1].set(False)] * 4
    start = ensemble.make(SPEC, algo_cfg(mask_prob=0.5)).init(jax.random.key(1))
    state, _ = trained(algo_cfg(mask_prob=0.5), masks)
    member = lambda tree, i: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
    chex.assert_trees_all_equal(member(start.params, 1), member(state.params, 1))
    for i in (0, 2):
        assert not np.allclose(member(start.params, i)["params"]["Dense_1"]["kernel"],
                               member(state.params, i)["params"]["Dense_1"]["kernel"])


def test_the_acting_member_is_drawn_in_proportion_to_its_possibility():
    agent = ensemble.make(SPEC, algo_cfg(action_selection="thompson", possibility_update="bayes"))
    state = agent.init(jax.random.key(0))
    p = np.array([1.0, 0.5, 0.25])
    state = state._replace(log_p=jnp.log(jnp.asarray(p, jnp.float32)))
    draws = jax.vmap(lambda k: agent.new_episode(state, k).acting.member)(jax.random.split(jax.random.key(1), 20000))
    frequency = np.bincount(np.asarray(draws), minlength=3) / 20000
    np.testing.assert_allclose(frequency, p / p.sum(), atol=0.015)  # 4+ standard errors
    # it acts with that member's greedy action
    net = q_network(typed(ensemble.CONFIGS, algo_cfg()), SPEC.num_actions, SPEC)
    for member in range(MEMBERS):
        chosen = state._replace(acting=ensemble.Thompson(jnp.int32(member)))
        q = ensemble.ensemble_q(net, chosen.params, jnp.arange(SIZE * SIZE))[:, member]
        acts = [int(agent.act(chosen, jnp.int32(o), jax.random.key(0), False)) for o in range(SIZE * SIZE)]
        np.testing.assert_array_equal(acts, np.asarray(q.argmax(-1)))


class Counter:
    """An agent module for the loop's hooks: it always moves left, counts the episodes `new_episode` saw, and
    asks for masks of 4 members at probability 1/2."""

    @staticmethod
    def make(spec, cfg):
        return Agent(init=lambda key: jnp.int32(0), act=lambda s, obs, key, explore: jnp.int32(0),
                     update=lambda s, b, key: (s, {"loss": jnp.float32(0)}),
                     new_episode=lambda s, key: s + 1,
                     replay_mask=lambda key: jax.random.bernoulli(key, 0.5, (4,)))


def test_the_loop_stores_masks_and_starts_each_episode():
    cfg = typed(dqn.CONFIGS, {**algo_cfg("dqn"), "train_every": 1, "buffer_size": 64})
    loop = Loop(ENV, ENV_PARAMS, Counter, cfg, 1)
    runner = loop.init_seed(jax.random.key(0), {})
    agent = Counter.make(SPEC, cfg)
    step = jax.jit(functools.partial(loop.iteration, agent, learn=jnp.bool_(False)))
    for _ in range(5 * SIZE + 2):  # five whole episodes and two steps of a sixth
        runner, _ = step(runner, None)
    assert int(runner.agent) == 5
    masks = np.asarray(replay.gather(runner.buffer, jnp.arange(5 * SIZE + 2)).mask)
    assert masks.shape == (5 * SIZE + 2, 4) and 0.3 < masks.mean() < 0.7 and len({m.tobytes() for m in masks}) > 4
    # an agent without the hooks stores no mask leaf at all (its buffer and checkpoints are as they were)
    plain = Loop(ENV, ENV_PARAMS, dqn, typed(dqn.CONFIGS, algo_cfg("dqn")), 1).init_seed(jax.random.key(0), {})
    assert plain.buffer.data.mask is None
