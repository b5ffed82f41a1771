"""Mean–Variance Possibilistic DQN: its action rules, losses and variance dynamics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax import ConfigError, compose_config
from possjax.agents import pdqn
from possjax.hyper import typed
from possjax.networks import q_network
from possjax.validation import check_values
from possjax.types import Transition
from omegaconf import OmegaConf


def algo_cfg(*overrides):
    return OmegaConf.to_container(compose_config(["algo=pdqn", *overrides]).algo, resolve=True)


def test_mev_prefers_the_uncertain_action_at_equal_means():
    mu = jnp.array([1.0, 1.0, -2.0, -2.0])
    log_var = jnp.log(jnp.array([0.01, 4.0, 0.01, 4.0]))
    scores = pdqn.action_scores(mu, log_var, "mev")
    assert scores[1] > scores[0] and scores[3] > scores[2]
    np.testing.assert_allclose(scores[0], (1 + np.sqrt(1 + 4 * 0.01)) / 2, rtol=1e-6)
    assert pdqn.action_scores(mu, log_var, "greedy")[0] == pdqn.action_scores(mu, log_var, "greedy")[1]
    np.testing.assert_allclose(pdqn.action_scores(mu, log_var, "logvar", 0.5), mu + 0.5 * log_var)


def test_kl_is_zero_only_at_the_target_and_w2_matches_its_formula():
    assert float(pdqn.kl_loss(1.0, 2.0, 1.0, 2.0)) == pytest.approx(0.0, abs=1e-7)
    assert float(pdqn.kl_loss(1.5, 2.0, 1.0, 2.0)) == pytest.approx(0.25 / 4)
    assert float(pdqn.kl_loss(1.0, 1.0, 1.0, 2.0)) > 0
    assert float(pdqn.w2_loss(2.0, 4.0, 1.0, 1.0)) == pytest.approx(1.0 + 1.0)


def test_trying_an_action_shrinks_its_variance_and_mev_then_explores_the_other():
    """A one-state bandit: both arms pay 1 and end the episode. Only arm 0 is tried."""
    spec = envs.EnvSpec(name="bandit", obs_shape=(1,), num_actions=2, max_episode_steps=1)
    cfg = algo_cfg("algo.lr=3e-3")
    agent, net = pdqn.make(spec, cfg), q_network(typed(pdqn.CONFIGS, cfg), 4, spec)
    state = agent.init(jax.random.PRNGKey(0))
    batch = Transition(obs=jnp.ones((64, 1)), action=jnp.zeros(64, jnp.int32), reward=jnp.ones(64),
                       next_obs=jnp.ones((64, 1)), terminated=jnp.ones(64, bool), truncated=jnp.zeros(64, bool))
    heads = jax.jit(lambda s: net.apply(s.params, jnp.ones(1)))
    update = jax.jit(agent.update)
    variances = []
    for i in range(300):
        state, metrics = update(state, batch, jax.random.PRNGKey(i))
        variances.append(float(jnp.exp(heads(state)[2])))
    out = heads(state)
    mu, var = out[:2], jnp.exp(out[2:])
    assert variances[-1] < 0.05 * variances[0]  # σ² of the tried arm falls towards the floor
    assert float(var[0]) < 0.1 * float(var[1])  # ... and far below the untried arm's
    assert abs(float(mu[0]) - 1.0) < 0.1
    # Give the untried arm the tried arm's mean: mev now picks it for its larger variance.
    equal_means = jnp.array([mu[0], mu[0]])
    assert int(jnp.argmax(pdqn.action_scores(equal_means, jnp.log(var), "mev"))) == 1


@pytest.mark.parametrize("override, message", [
    ("algo.action_selection=ucb", "action_selection must be one of mev, logvar, greedy"),
    ("algo.loss=mse", "loss must be one of kl, w2"),
])
def test_bad_options(override, message):
    with pytest.raises(ConfigError, match=message):
        check_values(compose_config(["algo=pdqn", override]))
