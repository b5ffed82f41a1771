"""Plot runs: `python -m experiments.plot RUN_DIR [RUN_DIR ...] [--out FILE] [--metric NAME]`.

Draws training-episode return against env steps (`--x episodes`: against the
episode number), smoothed by a trailing moving average over `--window` episodes
(default 20), mean ± std across seeds, one line per run. Legends read `env/algo` plus whatever config values differ between the
runs (so a sweep's variants are told apart). `--metric NAME` also draws a metric
from updates.csv (e.g. `loss`, or `weight` for every `weight_i` column).
A directory holding several runs (a Hydra multirun) counts as all of them.
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

GRID_POINTS = 100
WINDOW = 20  # episodes in each seed's running mean


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in (rows[0] if rows else {})}


def find_runs(paths: list[str], marker: str = "metrics.csv") -> list[Path]:
    """Run directories holding `marker`: each path is a run or a folder of runs (e.g. a multirun)."""
    runs = []
    for p in map(Path, paths):
        found = [p] if (p / marker).is_file() else sorted((c.parent for c in p.glob(f"**/{marker}")), key=_natural)
        if not found:
            raise SystemExit(f"error: {p} holds no run with a {marker} (none has finished an episode yet?)")
        runs.extend(found)
    return runs


def _natural(path: Path) -> list:
    """Sort key putting a multirun's job 2 before job 10."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(path))]


def _flat(cfg) -> dict:
    out = {}

    def walk(node, prefix):
        for k, v in node.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            else:
                out[f"{prefix}{k}"] = v

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return out


def labels(runs: list[Path]) -> list[str]:
    """`env/algo` plus the config values that differ between runs.

    A key counts when the runs that have it disagree on it, and shows only in
    their labels: an algo's own options (onestep's `samples` beside ddpg) are
    told apart by the algo's name, while a sweep's options still name each
    variant when a baseline without them (dqn beside ensembles) is compared.
    """
    flats = [_flat(OmegaConf.load(r / "config.yaml")) for r in runs]
    ignore = {"resume", "total_steps", "eval_every", "eval_video", "checkpoint_every", "log_every", "keep_checkpoints",
              "compile_cache", "env.name", "algo.name"}
    keys = sorted(set().union(*flats) - ignore)
    varying = [k for k in keys if len({str(f[k]) for f in flats if k in f}) > 1]
    names = [" ".join([f"{f['env.name']}/{f['algo.name']}"]
                      + [f"{k.removeprefix('algo.')}={f[k]}" for k in varying if k in f]) for f in flats]
    return [f"{n} ({r.name})" if names.count(n) > 1 else n for n, r in zip(names, runs)]


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean of the last `window` values (of fewer at the start)."""
    c = np.cumsum(np.insert(np.asarray(x, float), 0, 0.0))
    n = np.arange(1, len(x) + 1)
    lo = np.maximum(n - window, 0)
    return (c[n] - c[lo]) / (n - lo)


def episode_curves(returns, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode 1, 2, ... up to the fewest any seed has, and [seeds, episodes] moving averages of each seed's
    returns (`returns`: one array per seed)."""
    n = min(len(r) for r in returns)
    return np.arange(1, n + 1), np.array([moving_average(r[:n], window) for r in returns])


def return_curves(run: Path, x: str = "steps", window: int = WINDOW,
                  episodes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """x grid and [seeds, grid] moving-average training return (last `window` episodes).

    x="steps": an env-step grid; x="episodes": episode 1, 2, ... up to the fewest any seed has
    (or `episodes`, each seed's first N, as an episode-budget run counts them).
    """
    m = read_csv(run / "metrics.csv")
    seeds = np.unique(m["seed"]).astype(int)
    per_seed = [(m["step"][m["seed"] == s][:episodes], m["episode_return"][m["seed"] == s][:episodes]) for s in seeds]
    if x == "episodes":
        return episode_curves([r for _, r in per_seed], window)
    grid = np.linspace(min(st.min() for st, _ in per_seed), max(st.max() for st, _ in per_seed), GRID_POINTS)
    return grid, np.array([np.interp(grid, st, moving_average(r, window)) for st, r in per_seed])


def metric_curves(run: Path, metric: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{column: (steps, [seeds, steps])} for `metric` or its `metric_i` columns in updates.csv."""
    path = run / "updates.csv"
    if not path.is_file():
        return {}
    u = read_csv(path)
    cols = [c for c in u if c == metric or (c.startswith(metric + "_") and c[len(metric) + 1:].isdigit())]
    seeds = np.unique(u["seed"]).astype(int)
    steps = u["step"][u["seed"] == seeds[0]]
    return {c: (steps, np.array([u[c][u["seed"] == s] for s in seeds])) for c in cols}


def band(ax, x, ys, label, **kw):
    mean, std = ys.mean(0), ys.std(0)
    (line,) = ax.plot(x, mean, label=label, **kw)
    ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="run directories (or folders of runs)")
    parser.add_argument("--out", help="PNG to write (default: RUN_DIR/returns.png for one run, ./comparison.png else)")
    parser.add_argument("--metric", action="append", default=[], help="also plot this updates.csv metric")
    parser.add_argument("--x", choices=("steps", "episodes"), default="steps", help="x-axis of the return panel")
    parser.add_argument("--window", type=int, default=WINDOW, help=f"moving-average window in episodes (default {WINDOW})")
    parser.add_argument("--episodes", type=int, help="count only each seed's first N episodes (an episode budget)")
    args = parser.parse_args(argv)
    runs = find_runs(args.runs)
    out = Path(args.out) if args.out else (runs[0] / "returns.png" if len(runs) == 1 else Path("comparison.png"))

    panels = 1 + len(args.metric)
    fig, axes = plt.subplots(1, panels, figsize=(7 * panels, 4.5), squeeze=False)
    for run, label in zip(runs, labels(runs)):
        grid, curves = return_curves(run, args.x, args.window, args.episodes)
        band(axes[0, 0], grid, curves, label)
        for ax, metric in zip(axes[0, 1:], args.metric):
            for col, (steps, ys) in metric_curves(run, metric).items():
                band(ax, steps, ys, f"{label} {col}" if col != metric else label, lw=1)
    axes[0, 0].set(xlabel="episode" if args.x == "episodes" else "env steps per seed",
                   ylabel=f"training return ({args.window}-episode moving average)",
                   title="return: mean ± std across seeds")
    for ax, metric in zip(axes[0, 1:], args.metric):
        ax.set(xlabel="env steps per seed", ylabel=metric, title=f"{metric}: mean ± std across seeds")
    for ax in axes[0]:
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
