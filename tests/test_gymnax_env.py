"""gymnax/<id>: the adapter steps exactly as gymnax does, and tells termination from truncation.

gymnax's own `step` splits its key into (step, reset) keys as possjax's core does, so with the same
keys and actions both must give the same observations, rewards and flags, bit for bit, over
episodes with resets: possjax's `terminated` is gymnax's, its `truncated` gymnax's minus the steps
that also terminate.
"""

import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import ConfigError, compose_config, envs
from possjax.config import check_config

STEPS = 400
COPIES = 4


def both_rollouts(env_id: str, time_limit: int | None):
    """Observations, rewards and flags of possjax's gymnax/<env_id> and of gymnax's own auto-resetting `step`
    (its limit set to the same `time_limit`), from the same keys and random actions, `COPIES` rollouts."""
    ours, _ = envs.make(f"gymnax/{env_id}", time_limit=time_limit)
    theirs, params = gymnax.make(env_id)
    if time_limit is not None:
        params = params.replace(max_steps_in_episode=time_limit)
    space = theirs.action_space(params)

    def rollout(key, params):
        k_reset, k_run = jax.random.split(key)
        obs_ours, state_ours = ours.reset(k_reset, params)
        obs_theirs, state_theirs = theirs.reset(k_reset, params)

        def step(states, k):
            k_action, k_step = jax.random.split(k)
            action = space.sample(k_action)
            obs_o, s_o, r_o, term_o, trunc_o, info_o = ours.step(k_step, states[0], action, params)
            obs_t, s_t, r_t, term_t, trunc_t, info_t = theirs.step(k_step, states[1], action, params)
            flat = (obs_o, jnp.ravel(obs_t).astype(jnp.float32), info_o["final_obs"],
                    jnp.ravel(info_t["final_observation"]).astype(jnp.float32))
            return (s_o, s_t), (*flat, r_o, r_t, term_o, term_t, trunc_o, trunc_t)

        _, out = jax.lax.scan(step, (state_ours, state_theirs), jax.random.split(k_run, STEPS))
        return (obs_ours, jnp.ravel(obs_theirs).astype(jnp.float32)), out

    # The params go in as arguments, as gymnax's jitted step takes them: both sides then do the same float32 arithmetic
    # (as closed-over Python floats, some of CartPole's sums of params would be folded in float64).
    keys = jax.random.split(jax.random.PRNGKey(3), COPIES)
    return jax.device_get(jax.jit(jax.vmap(rollout, in_axes=(0, None)))(keys, params))


# CartPole (discrete) fails within ~20 random steps, so a limit of 30 gives both ends; Pendulum (Box actions)
# never terminates; DeepSea reaches its last row in exactly its limit (size) steps, gymnax flagging both.
@pytest.mark.parametrize("env_id, time_limit, ends", [
    ("CartPole-v1", 30, {"terminated", "truncated"}),
    ("Pendulum-v1", 50, {"truncated"}),
    ("DeepSea-bsuite", None, {"terminated"}),
])
def test_the_adapter_steps_as_gymnax_does(env_id, time_limit, ends):
    (first_ours, first_theirs), out = both_rollouts(env_id, time_limit)
    obs_o, obs_t, final_o, final_t, r_o, r_t, term_o, term_t, trunc_o, trunc_t = out
    if env_id == "DeepSea-bsuite":  # one-hot grids: possjax gives the index of the 1, -1 for the all-zero grid
        def index(grid):
            return np.where(grid.any(axis=-1), grid.argmax(axis=-1), -1)

        first_theirs, obs_t, final_t = index(first_theirs), index(obs_t), index(final_t)
        assert (final_t == -1).any() and obs_o.dtype == np.int32
    np.testing.assert_array_equal(first_ours, first_theirs)
    np.testing.assert_array_equal(obs_o, obs_t)  # after every reset too: the next episode's first observation
    np.testing.assert_array_equal(final_o, final_t)
    np.testing.assert_array_equal(r_o, np.asarray(r_t, np.float32))
    np.testing.assert_array_equal(term_o, term_t)
    np.testing.assert_array_equal(trunc_o, trunc_t & ~term_t)  # a step that ends both ways is a termination
    seen = {name for name, flags in (("terminated", term_o), ("truncated", trunc_o)) if flags.any()}
    assert seen == ends
    if env_id == "DeepSea-bsuite":
        assert (term_t & trunc_t).any(), "gymnax flags DeepSea's last step as both"


def test_specs_come_from_gymnax_spaces_and_params():
    acrobot, _ = envs.make("gymnax/Acrobot-v1")
    assert (acrobot.spec.num_actions, acrobot.spec.obs_shape, acrobot.spec.max_episode_steps) == (3, (6,), 500)
    breakout, _ = envs.make("gymnax/Breakout-MinAtar")  # (10, 10, 4) booleans, flattened, kept bool
    assert breakout.spec.obs_shape == (400,) and breakout.spec.discrete and breakout.spec.obs_dtype == "bool"
    obs, _ = breakout.reset(jax.random.PRNGKey(0))
    assert obs.dtype == jnp.bool_ and obs.shape == (400,) and breakout.spec.one_hot_size is None
    sea, _ = envs.make("gymnax/DeepSea-bsuite", size=5)
    assert (sea.spec.obs_shape, sea.spec.obs_dtype, sea.spec.one_hot_size, sea.spec.obs_size) == ((), "int32", 25, 25)
    car, _ = envs.make("gymnax/MountainCarContinuous-v0")
    assert (car.spec.action_low, car.spec.action_high, car.spec.max_episode_steps) == ((-1.0,), (1.0,), 999)
    pendulum, _ = envs.make("gymnax/Pendulum-v1", time_limit=0)
    assert pendulum.spec.max_episode_steps == envs.NO_TIME_LIMIT
    assert pendulum.spec.termination_on_obs is None  # no predicate on observations: the safe default


def test_unknown_gymnax_id_lists_gymnax_ids():
    with pytest.raises(ValueError, match=r"gymnax has no env 'Acrobot-v2'; its ids: CartPole-v1, .*Acrobot-v1"):
        envs.make("gymnax/Acrobot-v2")


@pytest.mark.parametrize("overrides, message", [
    (["env=gymnax/Pendulum-v1", "algo=zerostep", "algo.imagined_termination=true"],
     r"imagined_termination needs the env's termination predicate on observations; env=gymnax/Pendulum-v1 has none"),
    (["env=gymnax/Pendulum-v1", "algo=dqn"],
     r"^algo=dqn needs a discrete action space, but env=gymnax/Pendulum-v1 has a continuous \(1-dimensional box\) "
     r"action space. On env=gymnax/Pendulum-v1 these algos run: ddpg, onestep, zerostep. algo=dqn runs on "
     r"env=cartpole, .*gymnax/Acrobot-v1, so on any gymnax/<id> with discrete actions.$"),
    (["env=gymnax/Acrobot-v1", "algo=ddpg"],
     r"^algo=ddpg needs a continuous action space, .* these algos run: boot_dqn, dqn, ensemble, mv_ensemble, pdqn. algo=ddpg "
     r"runs on env=half_cheetah, .*gymnax/Pendulum-v1, so on any gymnax/<id> with Box actions and any brax/<name>.$"),
])
def test_refusals_name_what_runs(overrides, message):
    with pytest.raises(ConfigError, match=message):
        check_config(compose_config(overrides))
