"""Render a trained run: `python -m experiments.render RUN_DIR [--seed 0] [--episodes 1] [--out FILE.gif]`.

Loads the run's latest checkpoint, plays greedy episodes of one seed's policy and
writes them as a GIF (default RUN_DIR/policy_seed<seed>.gif).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory with a checkpoint (its latest intact one is played)")
    parser.add_argument("--seed", type=int, default=0, help="which seed's policy to play")
    parser.add_argument("--episodes", type=int, default=1, help="greedy episodes in the GIF, one after another (default 1)")
    parser.add_argument("--max-steps", type=int, default=None, help="cut each episode after this many steps")
    parser.add_argument("--fps", type=int, default=30, help="frames per second of the GIF (default 30)")
    parser.add_argument("--out", help="GIF path (default RUN_DIR/policy_seed<seed>.gif)")
    args = parser.parse_args(argv)

    import jax

    from possjax.envs.render import save_gif
    from possjax import ConfigError
    from possjax.train import MAX_EVAL_STEPS, load_run

    try:
        cfg, step, state, programs = load_run(args.run_dir)
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    if not 0 <= args.seed < cfg.num_seeds:
        raise SystemExit(f"error: --seed must be in [0, {cfg.num_seeds}), the run has {cfg.num_seeds} seeds")
    from possjax import agents

    env = programs.env
    agent = agents.get(cfg.algo.name).make(env.spec, agents.algo_config(cfg))  # this run's values
    params = env.default_params
    agent_state = jax.tree.map(lambda x: x[args.seed], state.agent)
    act = jax.jit(lambda s, o, k: agent.act(s, o, k, False))
    step_env = jax.jit(env.step, compiler_options=env.xla_options)
    limit = args.max_steps or min(env.spec.max_episode_steps, MAX_EVAL_STEPS)  # an env may have no time limit

    frames, returns = [], []
    key = jax.random.PRNGKey(args.seed)
    for _ in range(args.episodes):
        key, k_reset = jax.random.split(key)
        obs, env_state = env.reset(k_reset, params)
        frames.append(env.render(env_state, params))
        total = 0.0
        for _ in range(limit):
            key, k_act, k_env = jax.random.split(key, 3)
            obs, env_state, reward, terminated, truncated, info = step_env(k_env, env_state, act(agent_state, obs, k_act), params)
            total += float(reward)
            if terminated or truncated:
                break
            frames.append(env.render(env_state, params))
        returns.append(total)
    out = Path(args.out) if args.out else Path(args.run_dir) / f"policy_seed{args.seed}.gif"
    save_gif(frames, out, fps=args.fps)
    print(f"wrote {out}: {len(frames)} frames of {cfg.env.name}/{cfg.algo.name} at step {step}, "
          f"greedy returns {', '.join(f'{r:.1f}' for r in returns)}")


if __name__ == "__main__":
    main()
