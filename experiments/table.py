"""Summarise runs: `python -m experiments.table RUN_DIR [RUN_DIR ...]` (folders of runs count as all of them).

Prints one row per run: its label (env/algo plus the config values that differ
between the runs), the mean ± std across seeds of the mean return over the last
20 training episodes, the per-seed values, and env-steps/s. `--markdown` prints a
Markdown table.
"""

from __future__ import annotations

import argparse
import json

from possjax.experiments.plot import find_runs, labels


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args(argv)
    runs = find_runs(args.runs, marker="summary.json")
    rows = []
    for run, label in zip(runs, labels(runs)):
        s = json.loads((run / "summary.json").read_text())
        per_seed = s["mean_return_last_20_episodes"]
        rows.append((label, f"{s['mean_return_mean']:.1f} ± {s['mean_return_std']:.1f}",
                     " ".join(f"{r:.1f}" for r in per_seed), f"{s['env_steps_per_seed']}",
                     f"{s['env_steps_per_second']:,.0f}"))
    header = ("run", "return (last 20 eps), mean ± std over seeds", "per seed", "steps/seed", "env-steps/s")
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
