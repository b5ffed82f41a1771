"""Reproduce a figure of the thesis: `python -m experiments.reproduce FIGURE [scale=1] [seeds=3] [out=reproduce]`.

FIGURE is one of fig7_1, fig7_2, fig7_3, conclusions (Chapter 8's claims on the runs of 7.1
and 7.2), figB2, figB3, figB5, figB6, beyond_uncertainty, beyond_mev, beyond_resample or `all`;
or `deep_sea`, bsuite's deep-exploration protocol beyond the thesis (experiments/deep_sea.py: its
sizes, `sizes=10,20` for some of them, 10,000 episodes times `scale`, and its score), and
`deep_sea_stochastic`, bsuite's protocol on its stochastic DeepSea (the same options).
`scale` is the fraction of the thesis's episode budget (§6.3: 5,000 episodes per
seed, CartPole-v1 1,000); `scale.<env>=x` sets it for one env (e.g.
`scale=0.02 scale.cartpole=1`); `envs=` keeps only some of the figure's panels;
`seeds=N` runs N seeds per config (the thesis: 3) and writes `<out>/<figure>_<N>seeds/`.
`logger=tensorboard|wandb` also logs the runs there; `compile_cache=DIR|null`
moves (or turns off) XLA's compilation cache (default ~/.cache/possjax/xla).

`hydra/launcher=joblib|submitit_local|submitit_slurm [hydra.launcher.KEY=VALUE ...]`
runs the runs the figures still need as the jobs of one Hydra multirun (one job per
run, with all its seeds; possjax.experiments.reproduce_job) through that launcher,
waits for them, then draws the figures; the launcher's own files go to
`<out>/launches/<time>/`.

Every run of the sweep is an ordinary run directory of the normal training path
(`possjax.train` with `total_episodes`), under `<out>/runs/<env>/<config>/attempt_<n>/`:
a finished run (every seed has its N episodes) is reused, also by other figures
and smaller scales (each seed's first N episodes count); a killed one resumes
from its latest checkpoint into the next attempt. Then it writes
`<out>/<figure>/`: `<figure>.png` (one panel per env, as in the thesis),
`table.md`/`table.csv` and `claims.md` (see experiments/claims.py).
Rerunning a finished figure only redraws it.

`protocol=thesis_code` runs every config with the thesis code's settings
(docs/guides/thesis-code.md) under `<out>/runs_thesis_code/` and writes
`<out>/<figure>_thesis_code/`; `protocol=both` runs both and also writes
`<out>/<figure>_protocols/claims.md`, the claims judged on each side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import shutil
import textwrap
import sys
import time
from pathlib import Path

import numpy as np

from possjax.experiments.conf import PROTOCOLS
from possjax.experiments import thesis
from possjax.experiments.thesis import CONTINUOUS, DISCRETE, SEEDS as THESIS_SEEDS

EXPLORATION = ("deep_sea", "deep_sea_stochastic")  # protocols beyond the thesis's figures (experiments/deep_sea.py)
RUN_OVERRIDES = ("eval_every=0",)  # the thesis plots training returns; greedy evaluation would only cost time


@dataclasses.dataclass(frozen=True)
class Curve:
    label: str  # also names its run directory: the same label is the same config in every figure
    overrides: tuple[str, ...]

    @property
    def slug(self) -> str:
        return re.sub(r"[^A-Za-z0-9.=_-]+", "_", self.label).strip("_")


@dataclasses.dataclass(frozen=True)
class Figure:
    name: str
    title: str
    envs: tuple[str, ...]
    curves: tuple[Curve, ...]
    metrics: tuple[str, ...] = ()  # updates.csv metrics drawn in a second row (per env)
    beyond: bool = False  # an idea beyond the thesis against its thesis parents: not a claim of the thesis

    def episodes(self, env: str, scale: float) -> int:
        return max(1, math.ceil(thesis.episodes(env) * scale))


DQN = Curve("DQN", ("algo=dqn",))
MEV = Curve("MV-PDQN mev", ("algo=pdqn", "algo.action_selection=mev"))
LOGVAR = tuple(Curve(f"MV-PDQN logvar b={b}", ("algo=pdqn", "algo.action_selection=logvar", f"algo.beta={b}"))
               for b in (0.25, 0.5))


def ensemble(target: str, update: str, rule: str) -> Curve:
    return Curve(f"ens {target} {update} {rule}", ("algo=ensemble", f"algo.target={target}",
                                                    f"algo.possibility_update={update}", f"algo.action_selection={rule}"))


ENSEMBLES = tuple(ensemble(t, u, r) for t in ("independent", "conservative") for u in ("bayes", "ema", "none")
                  for r in ("mev", "vote"))
DDPG = Curve("DDPG", ("algo=ddpg",))
MV_ENSEMBLE = Curve("mv-ens", ("algo=mv_ensemble",))
MEV_COUNT = Curve("MV-PDQN mev count", ("algo=pdqn", "algo.action_selection=mev", "algo.variance_scaling=count"))


def model_based(kind: str, model: str, radius: float = 0.01) -> Curve:
    extra = (f"algo.radius={radius}",) if kind == "zerostep" else ()
    eps = f" eps={radius}" if kind == "zerostep" and radius != 0.01 else ""
    return Curve(f"{kind} {model}{eps}", (f"algo={kind}", f"algo.state_model={model}", *extra))


FIGURES = {f.name: f for f in (
    Figure("fig7_1", "Figure 7.1: Mean-Variance Possibilistic DQN against DQN", DISCRETE, (DQN, MEV, *LOGVAR)),
    Figure("fig7_2", "Figure 7.2 / B.1: the twelve Possibilistic Q-Ensemble variants and DQN", DISCRETE,
           (DQN, *ENSEMBLES), metrics=("weight_mean", "disagreement")),
    Figure("fig7_3", "Figure 7.3: possibilistic model-based actor-critics against DDPG (eps = 0.01)", CONTINUOUS,
           (DDPG, *(model_based(k, m) for k in ("zerostep", "onestep") for m in ("gaussian", "quantile")))),
    Figure("conclusions", "Chapter 8 and the abstract: the ensembles against MV-PDQN and DQN (the runs of Figures 7.1 "
           "and 7.2)", DISCRETE, (DQN, MEV, *LOGVAR, *ENSEMBLES)),
    Figure("figB2", "Figure B.2: mean possibility, Bayesian vs EMA update (CartPole, 5 members, mev)", ("cartpole",),
           tuple(ensemble("conservative", u, "mev") for u in ("bayes", "ema")), metrics=("weight_mean",)),
    Figure("figB3", "Figure B.3: ensemble disagreement, conservative vs independent target, no possibility update",
           ("cartpole",), tuple(ensemble(t, "none", "mev") for t in ("conservative", "independent")),
           metrics=("disagreement",)),
    Figure("figB5", "Figure B.5: atomic possibilistic Q-learning on the two-state MDP, by kernel width sigma",
           ("two_state",), tuple(Curve(f"atomic sigma={s}", ("algo=atomic", f"algo.sigma={s}", "log_every=500"))
                                 for s in (0.1, 0.5, 1.0, 3.0)), metrics=("greedy_action_0",)),
    Figure("figB6", "Figure B.6: zero-step sample radius eps = 0.01 vs 0.05", ("hopper", "sparse_hopper"),
           (model_based("zerostep", "gaussian", 0.01), model_based("zerostep", "gaussian", 0.05))),
    # Beyond the thesis: its Chapter 8 ideas against their thesis parents (the same labels reuse the same runs).
    Figure("beyond_uncertainty", "Beyond the thesis: an ensemble of mean-variance networks and count-scaled variance",
           ("stochastic_cartpole",), (MEV, ensemble("conservative", "ema", "mev"), MV_ENSEMBLE, MEV_COUNT,
                                      Curve("mv-ens count", ("algo=mv_ensemble", "algo.variance_scaling=count"))),
           beyond=True),
    Figure("beyond_mev", "Beyond the thesis: ranking actions by the true maximum expected value", ("lunar_lander",),
           (MEV, *(Curve(f"MV-PDQN {rule}", ("algo=pdqn", f"algo.action_selection={rule}"))
                   for rule in ("mev_sup", "mev_sup_relative"))), beyond=True),
    Figure("beyond_resample", "Beyond the thesis: resampling impossible ensemble members", ("cartpole",),
           (ensemble("conservative", "ema", "mev"),
            Curve("ens conservative ema mev resample", (*ensemble("conservative", "ema", "mev").overrides,
                                                          "algo.resample_below=0.01"))), beyond=True),
)}


# --- runs ------------------------------------------------------------------------------------------------------

def config_folder(out: Path, env: str, curve: Curve, protocol: str = "paper") -> Path:
    return out / ("runs" if protocol == "paper" else f"runs_{protocol}") / env / curve.slug


def run_base(out: Path, env: str, curve: Curve, protocol: str = "paper", seeds: int = THESIS_SEEDS) -> Path:
    """The folder of one config's attempts with `seeds` seeds (an older layout without seeds_<N>/ holds 3)."""
    folder = config_folder(out, env, curve, protocol)
    return folder if seeds == THESIS_SEEDS and attempts(folder) else folder / f"seeds_{seeds}"


def seed_counts(out: Path, env: str, curve: Curve, protocol: str = "paper") -> list[int]:
    """The seed counts this config has been run with, smallest first."""
    folder = config_folder(out, env, curve, protocol)
    found = {int(p.name.split("_")[1]) for p in folder.glob("seeds_*") if attempts(p)}
    return sorted(found | ({THESIS_SEEDS} if attempts(folder) else set()))


def complete_run(out: Path, env: str, curve: Curve, episodes: int, seeds: int,
                 protocol: str = "paper") -> Path | None:
    """A finished run of this config with at least `seeds` seeds and `episodes` episodes each (fewest seeds first).

    Seed i's key is split(key, N)[i] for every N and each seed runs on its own device, so the first `seeds` seeds of
    a larger run have the smaller run's keys. Their numbers are the smaller run's bit for bit for DQN, DDPG and the
    atomic agent (the last in tests/test_reproduce.py), not for the model-based agents: XLA's CPU compiler splits some
    of their loops into one part per device, which changes their float rounding with the seed count."""
    for count in seed_counts(out, env, curve, protocol):
        found = attempts(run_base(out, env, curve, protocol, count))
        if count >= seeds and found and is_complete(found[-1], episodes):
            return found[-1]
    return None


def figure_folder(out: Path, figure: "Figure", protocol: str = "paper", seeds: int = THESIS_SEEDS) -> Path:
    name = figure.name if protocol == "paper" else f"{figure.name}_{protocol}"
    return out / (name if seeds == THESIS_SEEDS else f"{name}_{seeds}seeds")


def attempts(base: Path) -> list[Path]:
    return sorted(base.glob("attempt_*"), key=lambda p: int(p.name.split("_")[1]))


def episodes_recorded(run: Path, num_seeds: int, upto_step: float = math.inf) -> np.ndarray:
    from possjax.logs import read_history
    from possjax.train import Budget

    return Budget.counts(read_history(run, upto_step).get("metrics.csv", []), num_seeds)


def is_complete(run: Path, episodes: int) -> bool:
    """A run whose metrics hold `episodes` episodes of every seed: all of them for a run that finished (it wrote
    summary.json; its checkpoints may be gone, as in an archive of its logs), else those up to its latest
    checkpoint (a resume drops the rows after it)."""
    from possjax import checkpoint

    if (run / "summary.json").is_file():
        num_seeds = int(json.loads((run / "summary.json").read_text())["num_seeds"])
        return bool(np.all(episodes_recorded(run, num_seeds) >= episodes))
    found = checkpoint.completed(run)
    if not found:
        return False
    num_seeds = int(json.loads((found[-1][1] / checkpoint.META).read_text())["num_seeds"])
    return bool(np.all(episodes_recorded(run, num_seeds, found[-1][0]) >= episodes))


def ensure_run(out: Path, env: str, curve: Curve, episodes: int, log=print, protocol: str = "paper",
               extra: tuple[str, ...] = (), seeds: int = THESIS_SEEDS) -> Path:
    """A finished attempt of this run holding `episodes` episodes of at least `seeds` seeds: reused, or the run
    with `seeds` seeds resumed or started. `extra`: overrides that do not change the run (e.g. logger=...), for
    a started and a resumed run alike."""
    import jax

    from possjax import checkpoint, compose_config, train

    done = complete_run(out, env, curve, episodes, seeds, protocol)
    if done is not None:
        if not (done.parent / "wall.json").is_file() and checkpoint.completed(done):  # killed after its budget's
            # checkpoint: its time up to there
            _add_wall(done.parent, _killed_seconds(done))
        return done
    base = run_base(out, env, curve, protocol, seeds)
    previous = attempts(base)
    finished = bool(previous) and (previous[-1] / "summary.json").is_file()
    if previous and not finished and not checkpoint.completed(previous[-1]):
        shutil.rmtree(previous[-1])  # killed before its first checkpoint (or its checkpoints are gone): nothing to keep
        previous = previous[:-1]
    new = base / f"attempt_{int(previous[-1].name.split('_')[1]) + 1 if previous else 1}"
    resumable = bool(previous) and bool(checkpoint.completed(previous[-1]))
    if previous and not resumable:  # a finished run of a smaller budget kept without its checkpoints: start afresh
        log(f"[{env} / {curve.label}] {previous[-1]} holds fewer episodes and no checkpoint to resume from")
    if resumable:
        if not (previous[-1] / "summary.json").is_file():  # killed: count its time up to the checkpoint it left
            _add_wall(base, _killed_seconds(previous[-1]))
        cfg = compose_config([f"resume={previous[-1]}", f"total_episodes={episodes}", *extra])
        how = f"resuming {previous[-1]} at step {checkpoint.latest(previous[-1])[0]}"
    else:
        cfg = compose_config([f"env={env}", *curve.overrides, *RUN_OVERRIDES, f"protocol={protocol}",
                              f"num_seeds={seeds}", f"total_episodes={episodes}", *extra])
        how = "starting"
    tag = "" if protocol == "paper" else f" ({protocol})"
    log(f"[{env} / {curve.label}{tag}] {how} -> {new} ({episodes} episodes per seed)")
    start = time.perf_counter()
    result = train(jax.random.PRNGKey(cfg.seed), cfg, run_dir=new, progress=False)
    wall = time.perf_counter() - start
    _add_wall(base, wall)
    log(f"[{env} / {curve.label}{tag}] done in {wall:.0f} s: {result.summary['env_steps_per_seed']} env steps per seed, "
        f"{result.summary['env_steps_per_second']:,.0f} env-steps/s")
    return new


def _killed_seconds(run: Path) -> float:
    from possjax import checkpoint

    return checkpoint.latest(run)[1].joinpath(checkpoint.META).stat().st_mtime - (run / "config.yaml").stat().st_mtime


def _add_wall(base: Path, seconds: float) -> None:
    path = base / "wall.json"
    total = json.loads(path.read_text())["seconds"] if path.is_file() else 0.0
    path.write_text(json.dumps({"seconds": total + seconds}))


def wall_seconds(base: Path) -> float:
    """Seconds the run's attempts took (a killed attempt counts up to its latest checkpoint)."""
    path = base / "wall.json"
    return json.loads(path.read_text())["seconds"] if path.is_file() else float("nan")


# --- results -----------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class RunData:
    """One run's first `episodes` episodes per seed and its update metrics, as numpy arrays."""

    env: str
    label: str
    episodes: int  # the budget N
    returns: list[np.ndarray]  # per seed, its first N episode returns (fewer if the run is short)
    episode_ends: list[np.ndarray]  # per seed, the env step at which each of those episodes ended
    updates: dict[str, np.ndarray]  # updates.csv columns (step, seed, metrics)
    wall_seconds: float = float("nan")
    warmup_steps: int = 0  # env steps before the first update (possjax.train.Schedule)
    steps_per_update: int = 1  # algo.train_every
    seeds_run: int = 0  # seeds of the run these are the first of

    @property
    def end_steps(self) -> list[int]:
        """Per seed, the env step at which its last counted episode ended."""
        return [int(e[-1]) if len(e) else 0 for e in self.episode_ends]

    @property
    def num_seeds(self) -> int:
        return len(self.returns)

    def final(self) -> np.ndarray:
        """Per seed: mean return over the final window (the last 10 % of the budget, experiments/judge.py)."""
        from possjax.experiments import judge

        return judge.window_means(judge.Config(self.label, self.returns, self.episode_ends, self.warmup_steps,
                                               self.steps_per_update), judge.FINAL)


def load_run_data(run: Path, env: str, label: str, episodes: int, seeds: int | None = None) -> RunData:
    """The run's first `episodes` episodes of its first `seeds` seeds (default: all its seeds)."""
    from possjax.experiments.plot import read_csv
    from possjax.train import Schedule

    from omegaconf import OmegaConf

    m = read_csv(run / "metrics.csv")
    cfg = OmegaConf.load(run / "config.yaml")
    seeds_run = int(cfg.num_seeds)
    returns, ends = [], []
    for s in range(seeds_run if seeds is None else min(seeds, seeds_run)):
        mine = m["seed"] == s if m else slice(0, 0)
        returns.append(m["episode_return"][mine][:episodes] if m else np.zeros(0))
        ends.append(m["step"][mine][:episodes].astype(np.int64) if m else np.zeros(0, np.int64))
    updates = read_csv(run / "updates.csv") if (run / "updates.csv").is_file() else {}
    if updates:
        updates = {k: v[updates["seed"] < len(returns)] for k, v in updates.items()}
    last = max(int(e[-1]) if len(e) else 0 for e in ends)
    if updates and (updates["step"] >= last).any():
        # the rows up to the chunk in which the last counted episode ended (a longer run's later rows do not count)
        cutoff = updates["step"][updates["step"] >= last].min()
        updates = {k: v[updates["step"] <= cutoff] for k, v in updates.items()}
    schedule = Schedule.of(cfg)
    return RunData(env, label, episodes, returns, ends, updates, wall_seconds(run.parent), schedule.warmup_steps,
                   int(cfg.algo.train_every), seeds_run)


def figure_data(out: Path, figure: Figure, scales: dict[str, float], protocol: str = "paper",
                seeds: int = THESIS_SEEDS) -> list[RunData]:
    """Each config's first `seeds` seeds: from a finished run with at least that many, else its latest run of
    exactly that many (unfinished: what it has so far)."""
    data = []
    for env in scales:
        episodes = figure.episodes(env, scales[env])
        for curve in figure.curves:
            found = complete_run(out, env, curve, episodes, seeds, protocol)
            if found is None:
                started = attempts(run_base(out, env, curve, protocol, seeds))
                found = started[-1] if started else None
            if found is not None and (found / "metrics.csv").is_file():
                data.append(load_run_data(found, env, curve.label, episodes, seeds))
    return data


def smoothing_window(episodes: int) -> int:
    """Moving-average window of the figures: 50 episodes, or a tenth of the budget when that is shorter."""
    return max(1, min(50, episodes // 10))


def draw(figure: Figure, data: list[RunData], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from possjax.experiments.plot import episode_curves

    envs = list(dict.fromkeys(d.env for d in data))
    rows, cols = 1 + len(figure.metrics), len(envs)
    if not figure.metrics and len(envs) == 4:  # the thesis's four envs: a 2 × 2 grid
        rows, cols = 2, 2
    fig, grid = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax in grid.flat:  # 13 configs in Figure 7.2: 20 colours, so no two lines of a panel share one
        ax.set_prop_cycle(color=plt.cm.tab20.colors if len(figure.curves) > 10 else plt.cm.tab10.colors)
    axes = grid if figure.metrics or len(envs) != 4 else grid.reshape(1, 4)
    for col, env in enumerate(envs):
        ax = axes[0, col]
        runs = [d for d in data if d.env == env]
        window = smoothing_window(runs[0].episodes)
        for d in runs:
            x, curves = episode_curves(d.returns, window)
            if len(x) == 0:
                continue
            (line,) = ax.plot(x, curves.mean(0), label=d.label, lw=1.2)
            ax.fill_between(x, curves.mean(0) - sample_std(curves), curves.mean(0) + sample_std(curves),
                            color=line.get_color(), alpha=0.15)
        ax.set(title=env, xlabel="episode", ylabel=f"return ({window}-episode moving average)")
        for row, metric in enumerate(figure.metrics, start=1):
            ax = axes[row, col]
            for d in runs:
                for name in _metric_columns(d.updates, metric):
                    seeds = d.updates["seed"].astype(int)
                    ys = [d.updates[name][seeds == s] for s in range(d.num_seeds)]
                    n = min(len(y) for y in ys)
                    if n == 0:
                        continue
                    ys = np.array([y[:n] for y in ys])
                    x = d.updates["step"][seeds == 0][:n]
                    suffix = "" if name == metric else f" {name}"
                    (line,) = ax.plot(x, ys.mean(0), label=d.label + suffix, lw=1, marker="." if n < 5 else None)
                    ax.fill_between(x, ys.mean(0) - sample_std(ys), ys.mean(0) + sample_std(ys), color=line.get_color(),
                                    alpha=0.15)
            ax.set(title=f"{env}: {metric}", xlabel="env steps per seed", ylabel=metric)
            ax.xaxis.set_major_locator(plt.MaxNLocator(5))
    for ax in grid.flat:
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=6 if len(figure.curves) > 6 else 7)
    fig.suptitle(textwrap.fill(f"{figure.title} — mean ± sample SD over seeds", 60 + 40 * (cols - 1)), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


BAND_REPS = 2_000  # seed resamples of a curve's bootstrap band


def bootstrap_band(curves: np.ndarray, reps: int = BAND_REPS, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """95 % percentile-bootstrap interval of the mean over seeds (axis 0), of one value per seed or of a whole
    curve per seed (a band): seeds resampled with replacement, whole curves at a time. With 3 seeds there are only
    10 distinct resamples, so the band is coarse."""
    draws = np.random.default_rng(seed).integers(0, len(curves), size=(reps, len(curves)))
    means = curves[draws].mean(axis=1)
    return np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def draw_seeds(figure: Figure, data: list[RunData], path: Path) -> None:
    """The learning curves one config per row and one env per column: each seed's own curve, their mean and its
    95 % bootstrap band, on one y scale per env, so a claim about a curve's shape (slower learning, still
    rising, a plateau) can be checked seed by seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from possjax.experiments.plot import episode_curves

    envs = list(dict.fromkeys(d.env for d in data))
    labels = list(dict.fromkeys(d.label for d in data))
    height = 1.9 * len(labels) + 0.9  # 0.9 in for the title
    fig, grid = plt.subplots(len(labels), len(envs), figsize=(3.6 * len(envs), height), squeeze=False,
                             sharex="col", sharey="col")
    for col, env in enumerate(envs):
        for row, label in enumerate(labels):
            ax = grid[row, col]
            found = [d for d in data if d.env == env and d.label == label]
            x, curves = episode_curves(found[0].returns, smoothing_window(found[0].episodes)) if found else ((), ())
            if len(x) == 0:
                ax.set_axis_off()
                continue
            for curve in curves:
                ax.plot(x, curve, lw=0.5, color="grey", alpha=0.7)
            low, high = bootstrap_band(curves)
            ax.fill_between(x, low, high, color="C0", alpha=0.3, lw=0)
            ax.plot(x, curves.mean(0), color="C0", lw=1.2)
            ax.set_title(f"{env}: {label}", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.3)
    fig.suptitle(textwrap.fill(f"{figure.title} — each seed (grey), their mean and its 95 % bootstrap band "
                               f"(moving averages of returns)", 55 + 40 * (len(envs) - 1)), fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.75 / height))
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _metric_columns(updates: dict, metric: str) -> list[str]:
    return [c for c in updates if c == metric or re.fullmatch(re.escape(metric) + r"_\d+", c)]


def sample_std(values: np.ndarray):
    """The sample standard deviation over seeds (axis 0; n − 1 in the denominator, NaN seeds left out): what a
    reader of "mean ± SD over seeds" takes it to be; a float for one value per seed, else an array."""
    values = np.asarray(values, float)
    out = np.nanstd(values, axis=0, ddof=1) if np.sum(np.isfinite(values), axis=0).min(initial=2) >= 2 else \
        np.full(values.shape[1:], np.nan)
    return float(out) if np.ndim(out) == 0 else out


def table_rows(data: list[RunData]) -> list[dict]:
    rows = []
    for d in data:
        final = d.final()
        rows.append({"env": d.env, "config": d.label, "budget_episodes": d.episodes,
                     "return_final_mean": float(np.nanmean(final)), "return_final_sample_std": sample_std(final),
                     "per_seed": " ".join(f"{v:.1f}" for v in final),
                     "episodes_reached": int(min(len(r) for r in d.returns)),
                     "env_steps_per_seed": int(max(d.end_steps)), "wall_seconds": d.wall_seconds})
    return rows


def write_table(rows: list[dict], folder: Path) -> str:
    import csv

    if rows:
        with (folder / "table.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    lines = ["| env | config | return, last 10 % of the budget (mean ± sample SD over seeds) | per seed | episodes reached / budget "
             "| env steps per seed | wall time (s) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['env']} | {r['config']} | {r['return_final_mean']:.1f} ± {r['return_final_sample_std']:.1f} "
                     f"| {r['per_seed']} | {r['episodes_reached']} / {r['budget_episodes']} | {r['env_steps_per_seed']:,} "
                     f"| {r['wall_seconds']:.0f} |")
    text = "\n".join(lines) + "\n"
    (folder / "table.md").write_text(text)
    return text


def seed_set(data: list[RunData]) -> str:
    """Which seeds a figure shows: "seeds 0–2", and of which runs when they are the first seeds of larger ones."""
    shown, larger = data[0].num_seeds, sorted({d.seeds_run for d in data if d.seeds_run > d.num_seeds})
    of = f" (the first {shown} of runs with {' or '.join(map(str, larger))} seeds)" if larger else ""
    return f"{shown} seeds, 0–{shown - 1}{of}"


def render(out: Path, figure: Figure, scales: dict[str, float], protocol: str = "paper",
           seeds: int = THESIS_SEEDS) -> Path:
    """Draw the figure, the table and the claims of `figure` from the runs under `out` of one protocol."""
    from possjax.experiments import claims

    folder = figure_folder(out, figure, protocol, seeds)
    folder.mkdir(parents=True, exist_ok=True)
    data = figure_data(out, figure, scales, protocol, seeds)
    if not data:
        raise SystemExit(f"error: {out} holds no {protocol} run of {figure.name}")
    draw(figure, data, folder / f"{figure.name}.png")
    draw_seeds(figure, data, folder / f"{figure.name}_seeds.png")
    write_table(table_rows(data), folder)
    results = claims.evaluate_all(claims.for_figure(figure.name), data)
    header = (f"# Claims of {figure.name}" + ("" if protocol == "paper" else f" (protocol={protocol})")
              + f"\n\n{figure.title}. Budget per seed: "
              + ", ".join(f"{env} {figure.episodes(env, s)} episodes (scale {s:g})" for env, s in scales.items())
              + f"; {seed_set(data)}.\n\n")
    (folder / "claims.md").write_text(header + claims.markdown(results))
    (folder / "claims.json").write_text(json.dumps([dataclasses.asdict(r) for r in results], indent=1, default=float))
    (folder / "scales.json").write_text(json.dumps(scales))
    return folder


def compare_protocols(out: Path, figure: Figure, scales: dict[str, float], protocols=PROTOCOLS,
                      seeds: int = THESIS_SEEDS) -> Path:
    """`<out>/<figure>_protocols/claims.md`: the figure's claims judged on each protocol's runs, side by side."""
    from possjax.experiments import claims

    folder = out / (f"{figure.name}_protocols" if seeds == THESIS_SEEDS else f"{figure.name}_protocols_{seeds}seeds")
    folder.mkdir(parents=True, exist_ok=True)
    results = {p: claims.evaluate_all(claims.for_figure(figure.name), figure_data(out, figure, scales, p, seeds))
               for p in protocols}
    (folder / "claims.md").write_text(f"# Claims of {figure.name}: {' vs '.join(protocols)}\n\n{figure.title}.\n\n"
                                      + claims.side_by_side(results))
    return folder


def figure_scales(figure: Figure, scale: float, envs: list[str] | None, env_scales: dict[str, float] | None) -> dict:
    """The figure's panels kept by `envs`, each with its scale."""
    chosen = [e for e in figure.envs if envs is None or e in envs]
    if not chosen:
        raise SystemExit(f"error: {figure.name} has no env among {', '.join(envs)}; its envs are {', '.join(figure.envs)}")
    return {e: (env_scales or {}).get(e, scale) for e in chosen}


def reproduce(name: str, scale: float = 1.0, out: str | Path = "reproduce", envs: list[str] | None = None,
              env_scales: dict[str, float] | None = None, log=print, protocols=("paper",),
              extra: tuple[str, ...] = (), seeds: int = THESIS_SEEDS, sizes: list[int] | None = None) -> Path:
    if name in EXPLORATION:
        from possjax.experiments import deep_sea

        return deep_sea.run(name, Path(out), scale, seeds, sizes or deep_sea.SIZES, log=log, extra=extra)
    figure = FIGURES[name]
    out = Path(out)
    scales = figure_scales(figure, scale, envs, env_scales)
    start = time.perf_counter()
    for protocol in protocols:
        for env in scales:
            for curve in figure.curves:
                ensure_run(out, env, curve, figure.episodes(env, scales[env]), log=log, protocol=protocol, extra=extra,
                           seeds=seeds)
        folder = render(out, figure, scales, protocol, seeds)
        log(f"{name}: {folder} written ({time.perf_counter() - start:.0f} s)")
    if len(protocols) > 1:
        folder = compare_protocols(out, figure, scales, protocols, seeds)
        log(f"{name}: {folder / 'claims.md'} written")
    return folder


def pending_runs(names: list[str], scale: float, out: Path, envs=None, env_scales=None, extra=(),
                 protocols=("paper",), seeds: int = THESIS_SEEDS) -> list[dict]:
    """The runs the figures still need (not yet holding their episodes), each once: figures share runs by label."""
    jobs = {}
    for name in names:
        figure = FIGURES[name]
        for env, env_scale in figure_scales(figure, scale, envs, env_scales).items():
            episodes = figure.episodes(env, env_scale)
            for protocol in protocols:
                for curve in figure.curves:
                    if complete_run(out, env, curve, episodes, seeds, protocol) is not None:
                        continue
                    job = jobs.setdefault((env, curve.slug, protocol), {
                        "out": str(Path(out).resolve()), "env": env, "label": curve.label, "protocol": protocol,
                        "overrides": list(curve.overrides), "extra": list(extra), "episodes": episodes,
                        "seeds": seeds})
                    job["episodes"] = max(job["episodes"], episodes)
    return list(jobs.values())


def launch(jobs: list[dict], out: Path, hydra_overrides: list[str], compile_cache: str | None, log=print,
           seeds: int = THESIS_SEEDS) -> Path:
    """Run `jobs` as one Hydra multirun of possjax.experiments.reproduce_job through the chosen launcher; returns
    once every job has ended (the launchers wait for their jobs)."""
    import subprocess

    folder = Path(out).resolve() / "launches" / time.strftime("%Y-%m-%d_%H-%M-%S")
    folder.mkdir(parents=True)
    (folder / "jobs.json").write_text(json.dumps(jobs, indent=1))
    cache = "null" if compile_cache is None else str(Path(compile_cache).expanduser())
    cmd = [sys.executable, "-m", "possjax.experiments.reproduce_job", "--multirun", f"jobs={folder / 'jobs.json'}",
           f"job=range(0,{len(jobs)})", f"hydra.sweep.dir={folder}", f"compile_cache={cache}", f"num_seeds={seeds}",
           *hydra_overrides]
    log(f"launching {len(jobs)} runs, one job each ({' '.join(o for o in hydra_overrides if o.startswith('hydra/'))}); "
        f"the launcher's files: {folder}")
    code = subprocess.run(cmd).returncode
    if code:
        raise SystemExit(f"error: the launch ended with exit code {code} (the jobs' logs: {folder}); rerunning the same "
                         "command reuses the finished runs and resumes the others.")
    return folder


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"scale must be positive (a fraction of the thesis's episode budget), got {text}")
    return value


def _seeds(text: str) -> int:
    if not text.isdigit() or int(text) < 2:
        raise argparse.ArgumentTypeError(f"seeds must be an integer of at least 2 (a paired comparison needs two), "
                                         f"got {text!r}")
    return int(text)


def _sizes(text: str) -> list[int]:
    from possjax.experiments import deep_sea

    sizes = [int(t) for t in text.split(",") if t.strip().isdigit()]
    if not sizes or len(sizes) != len(text.split(",")) or not set(sizes) <= set(deep_sea.SIZES):
        raise argparse.ArgumentTypeError(f"sizes must be a comma list of DeepSea's protocol sizes "
                                         f"({deep_sea.SIZES[0]}, {deep_sea.SIZES[1]}, ..., {deep_sea.SIZES[-1]}), "
                                         f"got {text!r}")
    return sizes


def _protocols(text: str) -> tuple[str, ...]:
    if text not in (*PROTOCOLS, "both"):
        raise argparse.ArgumentTypeError(f"protocol must be one of {', '.join(PROTOCOLS)} or both, got {text!r}")
    return PROTOCOLS if text == "both" else (text,)


def parser() -> argparse.ArgumentParser:
    """reproduce's options, given as KEY=VALUE (`--KEY=VALUE` works too); scale.<env>=, logger*= and hydra*= are
    taken out before (`parse`)."""
    found = argparse.ArgumentParser(prog="python -m experiments.reproduce", description=__doc__.split("\n\n")[0],
                                    usage="%(prog)s FIGURE|all [scale=X] [scale.<env>=X] [envs=a,b] [seeds=N] "
                                          "[out=DIR] [sizes=10,12,...] [protocol=paper|thesis_code|both] [logger=...] "
                                          "[compile_cache=DIR|null] [hydra/launcher=NAME hydra.launcher.KEY=VALUE ...]")
    found.add_argument("figure", choices=[*FIGURES, "all", *EXPLORATION], metavar="FIGURE",
                       help=f"{', '.join(FIGURES)} or all; or {', '.join(EXPLORATION)}")
    found.add_argument("--scale", type=_positive, default=1.0, help="fraction of the thesis's episode budget")
    found.add_argument("--envs", type=lambda text: text.split(","), default=None, help="only these of its envs")
    found.add_argument("--seeds", type=_seeds, default=THESIS_SEEDS, help="seeds per config (the thesis: 3)")
    found.add_argument("--out", default="reproduce", help="the reproduction's folder")
    found.add_argument("--sizes", type=_sizes, default=None,
                       help="deep_sea, deep_sea_stochastic: only these sizes (10, 12, ..., 50)")
    found.add_argument("--protocol", dest="protocols", type=_protocols, default=("paper",))
    found.add_argument("--compile_cache", default=compose_defaults().compile_cache,
                       type=lambda text: None if text in ("", "null", "None") else text)
    return found


def compose_defaults():
    """The CLI's config (experiments/conf/config.yaml) with no overrides: where defaults shared with it live."""
    from possjax import compose_config

    return compose_config([])


def parse(argv: list[str]) -> dict:
    if not argv:
        parser().print_usage(sys.stderr)
        raise SystemExit(2)
    hydra = [a for a in argv if a.split("=", 1)[0].lstrip("+~").startswith(("hydra/", "hydra."))]
    extra = [a for a in argv if a.split("=", 1)[0] == "logger" or a.startswith("logger.")]
    scales = [a for a in argv if a.startswith("scale.")]
    rest = [a if a.startswith("-") or "=" not in a else f"--{a}" for a in argv if a not in (*hydra, *extra, *scales)]
    known, unknown = parser().parse_known_args(rest)
    if unknown:
        parser().error(f"unknown argument(s) {' '.join(a.removeprefix('--') for a in unknown)} (see --help)")
    try:
        env_scales = {a.split("=", 1)[0][len("scale."):]: _positive(a.split("=", 1)[1]) for a in scales}
    except (argparse.ArgumentTypeError, ValueError, IndexError) as error:
        raise SystemExit(f"error: {error}") from None
    if hydra and not any(o.split("=", 1)[0].lstrip("+") == "hydra/launcher" for o in hydra):
        raise SystemExit("error: hydra.* arguments configure a launcher: name it with hydra/launcher=joblib, "
                         "submitit_local or submitit_slurm")
    names = list(FIGURES) if known.figure == "all" else [known.figure]
    if known.figure in EXPLORATION and hydra:
        raise SystemExit(f"error: {known.figure} runs its runs in this process; hydra/launcher is for the thesis's "
                         "figures")
    if known.sizes and known.figure not in EXPLORATION:
        raise SystemExit(f"error: sizes= is an option of {', '.join(EXPLORATION)}, not of {known.figure}")
    return {"names": names, "scale": known.scale, "out": known.out, "envs": known.envs, "env_scales": env_scales,
            "protocols": known.protocols, "extra": extra, "compile_cache": known.compile_cache, "hydra": hydra,
            "seeds": known.seeds, "sizes": known.sizes}


def main(argv=None) -> None:
    args = parse(sys.argv[1:] if argv is None else argv)
    from possjax.devices import prepare_cpu
    from possjax.experiments import cli, launchers

    cli.quiet_libraries()

    log = lambda m: print(m, flush=True)  # noqa: E731
    if args["hydra"]:  # the runs as launcher jobs, then the figures from their directories
        problem = launchers.missing_plugin(args["hydra"])
        if problem:
            raise SystemExit(f"error: {problem}")
        out, extra = Path(args["out"]), tuple(args["extra"])
        jobs = pending_runs(args["names"], args["scale"], out, args["envs"], args["env_scales"], extra,
                            args["protocols"], args["seeds"])
        if jobs:
            launch(jobs, out, args["hydra"], args["compile_cache"], log=log, seeds=args["seeds"])
        for name in args["names"]:
            figure = FIGURES[name]
            scales = figure_scales(figure, args["scale"], args["envs"], args["env_scales"])
            for protocol in args["protocols"]:
                log(f"{name}: {render(out, figure, scales, protocol, args['seeds'])} written")
            if len(args["protocols"]) > 1:
                log(f"{name}: {compare_protocols(out, figure, scales, args['protocols'], args['seeds']) / 'claims.md'} "
                    "written")
        return
    from possjax import Preempted
    from possjax.preemption import PREEMPTED_EXIT_CODE

    prepare_cpu(args["seeds"])  # before JAX's first computation: one CPU device per seed
    cli.use_compile_cache(args["compile_cache"])
    try:
        for name in args["names"]:
            reproduce(name, args["scale"], args["out"], args["envs"], args["env_scales"], log=log,
                      protocols=args["protocols"], extra=tuple(args["extra"]), seeds=args["seeds"], sizes=args["sizes"])
    except Preempted as err:
        where = ("before a run's training loop, with nothing to save" if err.step is None
                 else f"at env step {err.step} of a run, after its checkpoint")
        print(f"stopped by {err.signal_name} {where}; the same command again continues from there.", file=sys.stderr)
        raise SystemExit(PREEMPTED_EXIT_CODE) from None


if __name__ == "__main__":
    main()
