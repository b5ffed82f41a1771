"""DDPG: bounded actions, the bootstrapped target, config refusals, and learning a tiny continuous task.

`Point` (defined here, no MJX) is a 1-D point that must move to x = 1: the
model-based tests reuse it.
"""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax.envs.core import EnvSpec, Environment
from possjax import ConfigError, compose_config, train
from possjax import buffer as replay
from possjax.types import Transition
from possjax.agents import ddpg

CONF = pathlib.Path(__file__).resolve().parent.parent / "experiments" / "conf"


class Point(Environment):
    """x' = clip(x + 0.25 a, -2, 2), a in [-1, 1], reward -|x' - 1|, 30 steps, x0 ~ U(-1, 0).

    The random-ish initial policy scores about -45 an episode; moving to the goal
    at full speed and staying scores about -4.
    """

    spec = EnvSpec(name="point", obs_shape=(1,), max_episode_steps=30, action_low=(-1.0,), action_high=(1.0,))

    def reset_env(self, key, params):
        x = jax.random.uniform(key, (1,), jnp.float32, -1.0, 0.0)
        return x, x

    def step_env(self, key, state, action, params):
        x = jnp.clip(state + 0.25 * action, -2.0, 2.0)
        return x, x, -jnp.abs(x[0] - 1.0), jnp.bool_(False)


envs.register("point", Point)

# One config for every run on Point, so its programs compile once per algo.
POINT = ["env.name=point", "num_seeds=3", "total_steps=6000", "log_every=1000", "eval_every=6000", "eval_episodes=3",
         "checkpoint_every=0", "algo.learning_starts=300", "algo.batch_size=64", "algo.hidden=64",
         "algo.buffer_size=6000", "algo.train_every=2"]


def algo_cfg(name="ddpg", **overrides):
    """The plain dict `make` takes: algo `name`'s config dataclass (e.g. `DDPGConfig`) with `overrides`."""
    from possjax import agents
    from possjax.hyper import as_dict

    return as_dict(agents.config_class(name), **overrides)


def linear(kernel, bias):
    """Params of a `layers=0` MLP (a single Dense layer) with the given weights."""
    return {"params": {"Dense_0": {"kernel": jnp.asarray(kernel, jnp.float32), "bias": jnp.asarray(bias, jnp.float32)}}}


def hand_actor_critic(state):
    """μ ≡ 0.5 and Q(s, a) = 2 s + 4 a + 1, online and target (1-D state and action)."""
    actor, critic = linear([[0.0]], [np.arctanh(0.5)]), linear([[2.0], [4.0]], [1.0])
    return state._replace(actor=actor, critic=critic, target_actor=actor, target_critic=critic)


def test_actions_stay_in_an_asymmetric_box():
    spec = EnvSpec(name="box", obs_shape=(3,), max_episode_steps=10, action_low=(-2.0, 0.0), action_high=(2.0, 1.0))
    ac = ddpg.actor_critic(spec, algo_cfg(layers=2))
    state = ac.init(jax.random.PRNGKey(0))
    state = state._replace(actor=jax.tree.map(lambda p: 100.0 * p, state.actor))  # saturate the tanh
    obs = 10.0 * jax.random.normal(jax.random.PRNGKey(1), (2000, 3))
    keys = jax.random.split(jax.random.PRNGKey(2), 2000)
    for explore in (False, True):
        actions = jax.jit(jax.vmap(lambda o, k: ac.act(state, o, k, explore)))(obs, keys)
        assert actions.shape == (2000, 2)
        assert np.all(actions >= np.array([-2.0, 0.0])) and np.all(actions <= np.array([2.0, 1.0]))
    greedy = jax.jit(jax.vmap(lambda o, k: ac.act(state, o, k, False)))(obs, keys)
    assert np.abs(greedy).max(0)[0] > 1.99  # the box is reached (saturated), not shrunk

    # Exploration noise is 0.1 of the half-range per component, around the centre for a zero actor.
    zero = state._replace(actor=jax.tree.map(jnp.zeros_like, state.actor))
    noisy = jax.jit(jax.vmap(lambda o, k: ac.act(zero, o, k, True)))(obs, keys)
    np.testing.assert_allclose(noisy.std(0), [0.2, 0.05], rtol=0.1)
    np.testing.assert_allclose(noisy.mean(0), [0.0, 0.5], atol=0.02)


def test_critic_target_bootstraps_through_truncation_not_termination():
    spec = Point.spec
    ac = ddpg.actor_critic(spec, algo_cfg(layers=0, gamma=0.9))
    state = hand_actor_critic(ac.init(jax.random.PRNGKey(0)))
    f = lambda *x: jnp.asarray(x, jnp.float32)  # noqa: E731
    batch = Transition(obs=f([1.0], [1.0], [1.0]), action=f([0.3], [0.3], [0.3]), reward=f(2.0, 2.0, 2.0),
                       next_obs=f([1.5], [1.5], [1.5]), terminated=jnp.array([False, True, False]),
                       truncated=jnp.array([False, False, True]))
    _, metrics = jax.jit(ac.update)(state, batch, jax.random.PRNGKey(0))
    q = 2 * 1.0 + 4 * 0.3 + 1  # 4.2
    bootstrap = 2.0 + 0.9 * (2 * 1.5 + 4 * 0.5 + 1)  # 7.4: through the time limit too
    expected = np.mean([(q - bootstrap) ** 2, (q - 2.0) ** 2, (q - bootstrap) ** 2])
    np.testing.assert_allclose(metrics["loss"], expected, rtol=1e-5)
    np.testing.assert_allclose(metrics["q_mean"], q, rtol=1e-5)
    np.testing.assert_allclose(metrics["actor_loss"], -(2 * 1.0 + 4 * 0.5 + 1), rtol=1e-2)  # -Q(s, μ(s)), stepped critic


def test_update_moves_targets_by_tau():
    ac = ddpg.actor_critic(Point.spec, algo_cfg())
    state = ac.init(jax.random.PRNGKey(0))
    batch = Transition(jnp.ones((8, 1)), jnp.zeros((8, 1)), jnp.ones(8), jnp.ones((8, 1)), jnp.zeros(8, bool),
                       jnp.zeros(8, bool))
    new, _ = jax.jit(ac.update)(state, batch, jax.random.PRNGKey(1))
    for online, old, target in zip(jax.tree.leaves(new.critic), jax.tree.leaves(state.target_critic),
                                   jax.tree.leaves(new.target_critic)):
        np.testing.assert_allclose(target, 0.005 * online + 0.995 * old, rtol=1e-5, atol=1e-7)


def filled_buffer(transition, n=8):
    """A replay buffer holding `n` copies of one transition (so every draw gives the same numbers)."""
    data = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n, *jnp.shape(x))), transition)
    return replay.ReplayBuffer(data, jnp.int32(0), jnp.int32(n))  # full: the next write goes to slot 0


def test_diagnostics_by_hand():
    """μ(s) = mid + half tanh(b): one component at 0.995 of its half-range (saturated), one at 0.5;
    Q(s, a) = 2 s + 4 a_0 + a_1 + 1. One-step episodes s = 1, a = (0.3, 0.6), r = 2, s' = 1.5,
    terminated (the return is r) or truncated (r + γ Q⁻(s', μ⁻(s')), the bootstrapped tail)."""
    spec = EnvSpec(name="box", obs_shape=(1,), max_episode_steps=10, action_low=(-2.0, 0.0), action_high=(2.0, 1.0))
    ac = ddpg.actor_critic(spec, algo_cfg(layers=0, gamma=0.9))
    actor, critic = linear([[0.0, 0.0]], np.arctanh([0.995, 0.5])), linear([[2.0], [4.0], [1.0]], [1.0])
    state = ac.init(jax.random.PRNGKey(0))._replace(actor=actor, critic=critic, target_actor=actor,
                                                    target_critic=critic)
    f = lambda *x: jnp.asarray(x, jnp.float32)  # noqa: E731
    diagnose = jax.jit(ac.diagnose, static_argnums=3)
    for terminated in (True, False):
        buf = filled_buffer(Transition(f(1.0), f(0.3, 0.6), jnp.float32(2.0), f(1.5), jnp.bool_(terminated),
                                       jnp.bool_(not terminated)))
        metrics = diagnose(state, buf, jax.random.PRNGKey(1), 4)
        q = 2 * 1.0 + 4 * 0.3 + 0.6 + 1  # 4.8
        observed = 2.0 if terminated else 2.0 + 0.9 * (2 * 1.5 + 4 * 1.99 + 0.75 + 1)  # μ = (1.99, 0.5 + 0.25)
        np.testing.assert_allclose(metrics["actor_saturation"], 0.5)
        np.testing.assert_allclose(metrics["critic_q"], q, rtol=1e-5)
        np.testing.assert_allclose(metrics["observed_return"], observed, rtol=1e-5)
        np.testing.assert_allclose(metrics["overestimation"], q - observed, rtol=1e-4)
        assert float(metrics["observed_complete"]) == float(terminated)


@pytest.mark.parametrize("algo", ["ddpg", "zerostep", "onestep"])
def test_discrete_env_is_refused_with_a_clear_message(algo):
    with pytest.raises(ConfigError, match=r"env=cartpole has a discrete \(2 actions\) action space. On env=cartpole "
                                          r"these algos run: boot_dqn, dqn, ensemble, mv_ensemble, pdqn. algo=\w+ runs on env=half_cheetah, hopper"):
        train(None, compose_config(["env=cartpole", f"algo={algo}"]), progress=False)


def test_ddpg_learns_point():
    result = train(jax.random.PRNGKey(0), compose_config(POINT + ["algo=ddpg"]), progress=False)
    first = np.mean([result.returns(s)[:10].mean() for s in range(3)])
    last = np.mean(result.summary["mean_return_last_20_episodes"])
    final_eval = np.mean(result.summary["final_eval_return"])
    print(f"ddpg on point: first 10 episodes {first:.1f}, last 20 {last:.1f}, greedy eval {final_eval:.1f}")
    assert first < -25 and last > -12 and final_eval > -8
