"""Benchmark: `python -m experiments.bench ENV:ALGO [ENV:ALGO ...] [--steps N] [--seeds S] [-o KEY=VALUE ...]`.

Trains each (env, algo) pair in memory (no files, no evaluation) and prints its
compile seconds and env-steps/s: all seeds together, after compile, updates
included. `-o` passes config overrides to every pair (e.g. `-o algo.size=5`).
"""

from __future__ import annotations

import argparse


def bench(env: str, algo: str, steps: int, seeds: int, overrides: list[str]) -> dict:
    import jax

    import possjax

    cfg = possjax.compose_config([f"env={env}", f"algo={algo}", f"total_steps={steps}", f"num_seeds={seeds}",
                                  "eval_every=0", "checkpoint_every=0", *overrides])
    return possjax.train(jax.random.PRNGKey(0), cfg, progress=False).summary


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("pairs", nargs="+", metavar="ENV:ALGO")
    parser.add_argument("--steps", type=int, default=50_000, help="env steps per seed (default 50000)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("-o", "--override", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)

    from possjax.devices import prepare_cpu

    prepare_cpu(args.seeds)
    print(f"{'env':<22}{'algo':<12}{'seeds':>6}{'steps/seed':>12}{'compile s':>11}{'env-steps/s':>14}")
    for pair in args.pairs:
        env, _, algo = pair.partition(":")
        s = bench(env, algo, args.steps, args.seeds, args.override)
        print(f"{env:<22}{algo:<12}{args.seeds:>6}{s['env_steps_per_seed']:>12}{s['compile_seconds']:>11.1f}"
              f"{s['env_steps_per_second']:>14,.0f}", flush=True)


if __name__ == "__main__":
    main()
