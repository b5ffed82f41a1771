"""Evaluate a trained policy: `possjax-eval RUN_DIR [--seed I] [--episodes N] [--gymnasium]`
(from the checkout: `python -m experiments.evaluate ...`).

Loads seed I's greedy policy from the run's latest intact checkpoint (`possjax.load_policy`) and plays N
episodes of possjax's env with it in one compiled program: the episodes vmapped, each the greedy episode an
evaluation plays (`possjax.programs.greedy_episode`), so nothing runs per env step in Python. With
`--gymnasium` it also plays N episodes of the env's Gymnasium twin (a Python loop per step: Gymnasium is the
reference). Prints the mean ± std (over the episodes) of the return and the episode length for each.

Episode i of possjax's env starts from the reset key `split(PRNGKey(env_seed), N)[i]`, Gymnasium's from
`reset(seed=env_seed + i)` (`--env-seed`, default 0): independent draws of the same start distribution.
Both cut an episode at the run's time limit.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

# possjax's envs with an exact Gymnasium twin: the same dynamics, rewards, termination and time limit. The
# stochastic and sparse variants have none (noisy observations; other rewards).
GYMNASIUM_TWINS = {"cartpole": "CartPole-v1", "lunar_lander": "LunarLander-v3", "hopper": "Hopper-v5",
                   "walker2d": "Walker2d-v5", "half_cheetah": "HalfCheetah-v5"}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", help="the run directory whose checkpoint holds the policy (its latest intact one)")
    parser.add_argument("--seed", type=int, default=0, help="which seed's policy to evaluate (default 0)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes in each env (default 100)")
    parser.add_argument("--gymnasium", action="store_true", help="also in the env's Gymnasium twin")
    parser.add_argument("--env-seed", type=int, default=0, help="seeds the episodes' starts (default 0)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")

    import warnings

    from possjax.experiments import cli

    cli.quiet_libraries()
    warnings.formatwarning = lambda message, *_: f"warning: {message}\n"

    import jax

    from possjax import ConfigError, envs, load_policy
    from possjax.config import load_saved_config

    try:
        cfg = load_saved_config(args.run_dir, what="run directory")
        twin = gymnasium_twin(cfg.env.name) if args.gymnasium else None  # refused before anything is loaded
        policy = load_policy(args.run_dir, seed=args.seed)
    except ConfigError as err:
        _exit(2, f"error: {err}")
    env, params = envs.make(cfg.env.name, **envs.options(cfg.env))
    print(f"{policy.env}/{policy.algo}, seed {policy.seed} at env step {policy.step} ({policy.checkpoint})")
    keys = jax.random.split(jax.random.PRNGKey(args.env_seed), args.episodes)
    returns, lengths = possjax_episodes(policy, env, params, keys)
    print(line(f"possjax {cfg.env.name}", returns, lengths))
    if twin is not None:
        try:
            returns, lengths = gymnasium_episodes(policy, twin, env.spec, args.episodes, args.env_seed)
        except ConfigError as err:
            _exit(2, f"error: {err}")
        print(line(f"Gymnasium {twin}", returns, lengths))


def gymnasium_twin(env_name: str) -> str:
    from possjax import ConfigError

    if env_name not in GYMNASIUM_TWINS:
        raise ConfigError(f"env={env_name} has no exact Gymnasium twin; the envs that have one: "
                          + ", ".join(f"{name} ({twin})" for name, twin in GYMNASIUM_TWINS.items()) + ".")
    return GYMNASIUM_TWINS[env_name]


def possjax_episodes(policy, env, params, keys) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths of one greedy episode per key, all in one compiled, vmapped program."""
    import jax

    from possjax.programs import greedy_episode

    def episode(key):
        return greedy_episode(env, params, lambda obs, _: policy.act(obs), key)

    return tuple(np.asarray(x) for x in jax.jit(jax.vmap(episode), compiler_options=env.xla_options)(keys))


def gymnasium_episodes(policy, twin: str, spec, episodes: int, env_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths of `episodes` episodes of Gymnasium's `twin`, cut at possjax's time limit."""
    import gymnasium as gym

    from possjax.programs import MAX_EVAL_STEPS

    env = gym.make(twin, max_episode_steps=min(spec.max_episode_steps, MAX_EVAL_STEPS))
    to_gymnasium = action_mapping(env.action_space, spec, twin)
    returns, lengths = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=env_seed + i)
        total, length, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(to_gymnasium(policy(obs)))
            total, length, done = total + float(reward), length + 1, terminated or truncated
        returns.append(total)
        lengths.append(length)
    env.close()
    return np.asarray(returns), np.asarray(lengths)


def action_mapping(space, spec, twin: str):
    """possjax's action as the twin takes it. The continuous envs write the action to the actuators' controls
    as Gymnasium does, so the same box is the same action: a box that differs is refused, not rescaled."""
    from possjax import ConfigError

    if spec.discrete:
        if getattr(space, "n", None) != spec.num_actions:
            raise ConfigError(f"{twin}'s action space is {space}, not {spec.num_actions} discrete actions.")
        return lambda action: int(action)
    if space.shape != (spec.action_dim,) or not (np.allclose(space.low, spec.action_low)
                                                 and np.allclose(space.high, spec.action_high)):
        raise ConfigError(f"{twin}'s action box is {space}, possjax's [{spec.action_low}, {spec.action_high}].")
    return lambda action: np.asarray(action, np.float64)


def line(name: str, returns: np.ndarray, lengths: np.ndarray) -> str:
    return (f"{name}: return {returns.mean():.2f} ± {returns.std():.2f}, length {lengths.mean():.1f} ± "
            f"{lengths.std():.1f} over {len(returns)} episodes")


def _exit(code: int, message: str) -> None:
    print(message, file=sys.stderr)
    sys.exit(code)


if __name__ == "__main__":
    main()
