"""Summarise runs: `python -m experiments.table RUN_DIR [RUN_DIR ...]` (folders of runs count as all of them).

Prints one row per run: its label (env/algo plus the config values that differ
between the runs), the mean ± std across seeds of the mean return over the last
20 training episodes, the per-seed values, and env-steps/s. `--last N` averages
the last N episodes instead and `--episodes N` counts only each seed's first N
episodes (an episode-budget run's results), both read from metrics.csv.
`--markdown` prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from possjax.experiments.plot import find_runs, labels, read_csv


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run directories (or folders of runs: each run in them)")
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table instead of aligned text")
    parser.add_argument("--last", type=int, help="episodes in each seed's final mean (default: the summary's 20)")
    parser.add_argument("--episodes", type=int, help="count only each seed's first N episodes")
    args = parser.parse_args(argv)
    last = args.last or 20
    runs = find_runs(args.runs, marker="summary.json")
    rows = []
    for run, label in zip(runs, labels(runs)):
        s = json.loads((run / "summary.json").read_text())
        per_seed = s["mean_return_last_20_episodes"]
        if args.last or args.episodes:
            m = read_csv(run / "metrics.csv")
            per_seed = [float(np.mean(m["episode_return"][m["seed"] == seed][:args.episodes][-last:]))
                        for seed in np.unique(m["seed"]).astype(int)]
        rows.append((label, f"{np.mean(per_seed):.1f} ± {np.std(per_seed):.1f}",
                     " ".join(f"{r:.1f}" for r in per_seed), f"{s['env_steps_per_seed']}",
                     f"{s['env_steps_per_second']:,.0f}"))
    header = ("run", f"return (last {last} eps), mean ± std over seeds", "per seed", "steps/seed", "env-steps/s")
    if args.markdown:
        print("| " + " | ".join(header) + " |\n|" + "---|" * len(header))
        for row in rows:
            print("| " + " | ".join(row) + " |")
    else:
        widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
        for row in [header, *rows]:
            print("  ".join(c.ljust(w) for c, w in zip(row, widths)))


if __name__ == "__main__":
    main()
