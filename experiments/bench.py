"""Benchmark: `python -m experiments.bench ENV[,KEY=VALUE...]:ALGO [...] [--steps N] [--seeds S] [--collect] [-o KEY=VALUE ...]`.

Trains each (env, algo) pair in memory (no files, no evaluation) and prints its
compile seconds and env-steps/s: all seeds together, after compile, updates
included. `--collect` then runs the same compiled program with updates switched off
(env steps, acting, buffer writes: the cost of the environment alone; the warm-up
runs this way) and prints how much the updates add on top. Its compile column
says "same": a run compiles one program for warm-up and learning. `-o` passes
config overrides to every pair (e.g. `-o algo.size=5`); `ENV,KEY=VALUE` sets one env's
constructor argument (`gymnax/DeepSea-bsuite,size=50:pdqn` is `env.size=50` for that pair).

Compiles are cold: only the CLI (`experiments.run`, its `compile_cache` option)
switches on XLA's persistent compilation cache, never this command.
"""

from __future__ import annotations

import argparse
import importlib
import time


def _config(env: str, algo: str, steps: int, seeds: int, overrides: list[str]):
    import possjax

    return possjax.compose_config([f"env={env}", f"algo={algo}", f"total_steps={steps}", f"num_seeds={seeds}",
                                   "eval_every=0", "checkpoint_every=0", *overrides])


def bench(env: str, algo: str, steps: int, seeds: int, overrides: list[str]) -> dict:
    import jax

    import possjax

    cfg = _config(env, algo, steps, seeds, overrides)
    return possjax.train(jax.random.PRNGKey(0), cfg, progress=False).summary


def bench_collect(env: str, algo: str, steps: int, seeds: int, overrides: list[str]) -> dict:
    """The training loop's program with updates off: env-steps/s (all seeds); compiled here unless `bench` did."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec

    training = importlib.import_module("possjax.train")  # the module, not the `train` function
    cfg = _config(env, algo, steps, seeds, overrides)
    programs = training.PROGRAMS.get(cfg, seeds)
    schedule = training.Schedule.of(cfg)
    hp = jax.device_put(training._lane_inputs([cfg]), NamedSharding(training.seed_mesh(seeds), PartitionSpec("seed")))
    runner = programs.init(training.seed_keys(jax.random.PRNGKey(0), seeds), hp)
    blocks = schedule.chunk_blocks
    chunk, _ = programs.compiled(("chunk", blocks), lambda: programs.chunk(blocks).lower(runner, hp, False, blocks))
    runner = jax.block_until_ready(chunk(runner, hp, False, blocks))[0]  # first run off the clock
    chunks = max(1, steps // schedule.chunk_steps)
    start = time.perf_counter()
    for _ in range(chunks):
        runner = jax.block_until_ready(chunk(runner, hp, False, blocks))[0]
    seconds = time.perf_counter() - start
    return {"env_steps_per_second": chunks * schedule.chunk_steps * seeds / seconds}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("pairs", nargs="+", metavar="ENV:ALGO",
                        help="e.g. cartpole:dqn gymnax/Acrobot-v1:dqn gymnax/DeepSea-bsuite,size=30:pdqn")
    parser.add_argument("--steps", type=int, default=50_000, help="env steps per seed (default 50000)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds trained together (on CPU one device each; default 3)")
    parser.add_argument("--collect", action="store_true", help="also time the loop without updates")
    parser.add_argument("-o", "--override", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override for every pair, e.g. -o algo.size=5 (repeatable)")
    args = parser.parse_args(argv)

    from possjax.devices import prepare_cpu

    prepare_cpu(args.seeds)
    width = max(22, *(len(pair.rpartition(":")[0]) + 2 for pair in args.pairs))
    print(f"{'env':<{width}}{'algo':<12}{'mode':<10}{'seeds':>6}{'steps/seed':>12}{'compile s':>11}"
          f"{'env-steps/s':>14}{'updates add':>13}")
    for pair in args.pairs:
        shown, _, algo = pair.rpartition(":")  # the env may hold a colon itself (package.module:function)
        env, *options = shown.split(",")
        overrides = [*args.override, *(f"env.{option}" for option in options)]
        s = bench(env, algo, args.steps, args.seeds, overrides)
        extra = ""
        if args.collect:
            collect = bench_collect(env, algo, args.steps, args.seeds, overrides)
            extra = f"{collect['env_steps_per_second'] / s['env_steps_per_second'] - 1:>+12.0%}"
        print(f"{shown:<{width}}{algo:<12}{'train':<10}{args.seeds:>6}{s['env_steps_per_seed']:>12}"
              f"{s['compile_seconds']:>11.1f}{s['env_steps_per_second']:>14,.0f}{extra}", flush=True)
        if args.collect:
            print(f"{shown:<{width}}{algo:<12}{'collect':<10}{args.seeds:>6}{args.steps:>12}{'same':>11}"
                  f"{collect['env_steps_per_second']:>14,.0f}", flush=True)


if __name__ == "__main__":
    main()
