"""What a run records: CSV metrics, summary.json, and the progress bar.

Files in a run directory:
  config.yaml   the resolved config (what `resume=` reads back)
  metrics.csv   one row per finished training episode: step, seed, episode_return, episode_length, and the
                env's per-episode quantities where it declares some (`EnvSpec.episode_info`, e.g.
                deep_sea_stochastic's bad_episode), each at the episode's last step
  eval.csv      one row per seed and evaluation: step, seed, mean_return
  updates.csv   one row per seed and chunk: step, seed, the agent's metrics averaged over the chunk
  summary.json  final mean return per seed, env-steps/s, compile seconds
  videos/       with eval_video=true: step_<N>.gif, seed 0's first greedy episode of each evaluation

With `logger=tensorboard` or `logger=wandb` the same rows also go to that logger (`possjax.loggers`).
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from possjax import loggers
from possjax import videos
from possjax.types import ConfigError
from possjax.rundir import RunDir
from possjax.sweep import SWEEP_CONFIG, SWEEP_SUMMARY

EPISODE_COLUMNS = ("step", "seed", "episode_return", "episode_length")
EVAL_COLUMNS = ("step", "seed", "mean_return")
RECENT = 20  # episodes in "recent mean return"


def mean_of_last(values: np.ndarray, n: int = RECENT) -> float:
    return float(np.mean(values[-n:])) if len(values) else float("nan")


def _flatten_metrics(metrics: dict) -> dict[str, np.ndarray]:
    """{name: [seeds, blocks, *k]} -> {name or name_i: [seeds]} averaged over blocks."""
    flat = {}
    for name in sorted(metrics):
        value = np.asarray(metrics[name], np.float64).mean(axis=1)
        if value.ndim == 1:
            flat[name] = value
        else:
            for i in range(value.shape[1]):
                flat[f"{name}_{i}"] = value[:, i]
    return flat


class _Table:
    """Rows kept in memory and, with a path, appended to a CSV file; `kind` names the table for a logger."""

    def __init__(self, kind: str, path: Path | None, columns=None):
        self.kind, self.path, self.columns, self.rows = kind, path, columns, []

    def add(self, rows: list[dict]) -> None:
        if not rows:
            return
        if self.columns is None:
            self.columns = tuple(rows[0])
        fresh = self.path is not None and not self.path.exists()
        self.rows.extend(rows)
        if self.path is not None:
            with self.path.open("a", newline="") as f:
                writer = csv.DictWriter(f, self.columns)
                if fresh:
                    writer.writeheader()
                writer.writerows(rows)

    def start_with(self, rows: list[dict]) -> None:
        """Make the table, and its file, hold just `rows` (an earlier run's, carried over). The file is replaced
        atomically: a run continued in place drops its rows past the checkpoint, never the ones before."""
        self.rows, final = [], self.path
        if final is None:
            self.add(rows)
            return
        self.path = final.with_name(final.name + ".tmp")
        self.path.unlink(missing_ok=True)
        try:
            self.add(rows)
        finally:
            tmp, self.path = self.path, final
        if rows:
            os.replace(tmp, final)
        else:
            final.unlink(missing_ok=True)

    def arrays(self) -> dict[str, np.ndarray]:
        return {c: np.array([r[c] for r in self.rows]) for c in (self.columns or ())}


def _value(x: np.ndarray) -> int | float:
    """One logged value of a per-episode quantity: an int for a flag or a count, else a float."""
    return int(x) if x.dtype.kind in "biu" else float(x)


class RunLog:
    """One run's tables (`episode_info`: the env's per-episode quantities, extra columns of metrics.csv)."""

    def __init__(self, run_dir: str | Path | None, cfg: DictConfig, continuing: bool = False,
                 episode_info: tuple[str, ...] = ()):
        self.cfg = cfg
        self.dir = Path(run_dir) if run_dir is not None else None
        self.claim, self.logger = None, None
        if self.dir is not None:
            self.claim = RunDir(self.dir, continuing)  # refuses a directory in use or already holding a run
            try:
                save_config(cfg, self.dir / "config.yaml")
                self.logger = loggers.make(cfg, self.dir)  # None for logger=csv
            except BaseException:
                self.claim.release()
                raise
        path = (lambda name: self.dir / name) if self.dir is not None else (lambda name: None)
        self.episode_table = _Table("train", path("metrics.csv"), (*EPISODE_COLUMNS, *episode_info))
        self.eval_table = _Table("eval", path("eval.csv"), EVAL_COLUMNS)
        self.update_table = _Table("update", path("updates.csv"))
        self.bar = None
        self.episode_limit = None  # with an episode budget N: the summary's recent returns are of each seed's first N

    # --- recording -------------------------------------------------------------
    def _record(self, table: _Table, rows: list[dict]) -> None:
        """Append rows to a table (and its CSV), then hand the same rows to the logger."""
        table.add(rows)
        if self.logger is not None and rows:
            self.logger.rows(table.kind, rows)

    def episodes(self, start_step: int, episodes) -> None:
        done, returns, lengths, per_episode = episodes  # each [seeds, steps]; per_episode: {key: [seeds, steps]}
        done, returns, lengths = np.asarray(done), np.asarray(returns), np.asarray(lengths)
        per_episode = {k: np.asarray(v) for k, v in per_episode.items()}
        seeds, steps = np.nonzero(done)
        order = np.lexsort((seeds, steps))  # by step, then seed
        self._record(self.episode_table, [
            {"step": start_step + int(t) + 1, "seed": int(s), "episode_return": float(returns[s, t]),
             "episode_length": int(lengths[s, t]), **{k: _value(v[s, t]) for k, v in per_episode.items()}}
            for s, t in zip(seeds[order], steps[order])])

    def updates(self, step: int, metrics: dict) -> None:
        flat = _flatten_metrics(metrics)
        num_seeds = next(iter(flat.values())).shape[0]
        self._record(self.update_table, [{"step": step, "seed": s, **{k: float(v[s]) for k, v in flat.items()}}
                                         for s in range(num_seeds)])

    def evals(self, step: int, returns: np.ndarray) -> None:
        self._record(self.eval_table, [{"step": step, "seed": s, "mean_return": float(np.mean(r))}
                                       for s, r in enumerate(np.asarray(returns))])

    def video(self, step: int, video, seed: int = 0) -> None:
        """An evaluation episode's GIF (`possjax.videos`) to videos/step_<step>.gif, and to the logger."""
        path = videos.path_of(self.dir, step)
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(video.gif)
        if self.logger is not None:
            self.logger.video("eval/video", video, path, seed, step)

    def carry_over(self, history: dict[str, list[dict]]) -> None:
        """Start this run's tables with an earlier run's rows (see `read_history`), and hand them to the logger."""
        for table, name in ((self.episode_table, "metrics.csv"), (self.eval_table, "eval.csv"),
                            (self.update_table, "updates.csv")):
            rows = history.get(name, [])
            table.start_with(rows)
            if self.logger is not None and rows:
                self.logger.rows(table.kind, rows)

    # --- progress ----------------------------------------------------------------
    def start(self, step: int, total: int, show: bool) -> None:
        if show:
            from tqdm import tqdm

            name = f"{self.cfg.env.name}/{self.cfg.algo.name}"
            self.bar = tqdm(total=total, initial=step, desc=name, unit="step", file=sys.stderr,
                            dynamic_ncols=True, smoothing=0.1)
            self._last_step = step

    def recent_returns(self) -> list[float]:
        arrays = self.episode_table.arrays()
        if not self.episode_table.rows:
            return [float("nan")] * self.cfg.num_seeds
        return [mean_of_last(arrays["episode_return"][arrays["seed"] == s][:self.episode_limit])
                for s in range(self.cfg.num_seeds)]

    def progress(self, step: int, timing: dict) -> None:
        """After every chunk: the env-steps/s so far to the logger (which then writes out its rows), and the bar."""
        rate = timing["train_env_steps"] / max(timing["train_seconds"], 1e-9)
        self.log_rate(step, rate)
        if self.bar is None:
            return
        self.bar.update(step - self._last_step)
        self._last_step = step
        recent = " ".join(f"{r:.1f}" for r in self.recent_returns())
        self.bar.set_postfix_str(f"{rate:,.0f} env-steps/s (all seeds) | return, last {RECENT} eps per seed: {recent}")

    def log_rate(self, step: int, rate: float) -> None:
        """The env-steps/s so far to the logger, which then writes out its rows."""
        if self.logger is not None:
            self.logger.scalar("perf/env_steps_per_second", rate, step)
            self.logger.flush()

    def close(self) -> None:
        """Close the progress bar and the logger, and give the run directory back."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        try:
            if self.logger is not None:
                self.logger.close(failed=sys.exc_info()[0] is not None)  # train's `finally`: an exception is in flight
                self.logger = None
        finally:
            if self.claim is not None:
                self.claim.release()

    # --- results -----------------------------------------------------------------
    def summary(self, step: int, timing: dict) -> dict:
        recent = self.recent_returns()
        summary = {
            "env": self.cfg.env.name, "algo": self.cfg.algo.name, "num_seeds": self.cfg.num_seeds,
            "env_steps_per_seed": step,
            f"mean_return_last_{RECENT}_episodes": recent,
            "mean_return_mean": float(np.mean(recent)), "mean_return_std": float(np.std(recent)),
            "env_steps_per_second": timing["train_env_steps"] / max(timing["train_seconds"], 1e-9),
            "compile_seconds": timing["compile_seconds"],
            "train_seconds": timing["train_seconds"],
        }
        evals = self.eval_table.arrays()
        if self.eval_table.rows:
            last = evals["step"] == evals["step"].max()
            summary["final_eval_return"] = [float(v) for v in evals["mean_return"][last]]
        if self.dir is not None:
            (self.dir / "summary.json").write_text(json.dumps(summary, indent=1))
        if self.logger is not None:
            self.logger.summary(summary)
        return summary

    def episode_arrays(self):
        return self.episode_table.arrays()

    def eval_arrays(self):
        return self.eval_table.arrays()

    def update_arrays(self):
        return self.update_table.arrays()


def _lanes(tree, variant: int, num_seeds: int):
    """One variant's part of host arrays with a leading lane axis (variant-major, num_seeds lanes each)."""
    if isinstance(tree, dict):
        return {k: _lanes(v, variant, num_seeds) for k, v in tree.items()}
    if isinstance(tree, (tuple, list)):
        return type(tree)(_lanes(v, variant, num_seeds) for v in tree)
    return np.asarray(tree)[variant * num_seeds:(variant + 1) * num_seeds]


class SweepLog:
    """The RunLogs of a sweep's variants behind RunLog's interface.

    The loop hands it host arrays with a leading lane axis (variant-major,
    num_seeds lanes per variant); each variant's RunLog gets its own part and
    writes an ordinary run directory, `run_dir/<variant name>/`. The sweep's own
    directory holds sweep.yaml (its config, what `resume=` reads) and sweep.json.
    A single run is the sweep of one unnamed variant: exactly its RunLog, in `run_dir`.
    Each variant's logger (`logger=`) is that of its run directory, as for a run alone: TensorBoard
    event files in it, or one W&B run per variant.
    """

    def __init__(self, run_dir: str | Path | None, variants: list, sweep_cfg: DictConfig | None = None,
                 continuing: bool = False, episode_info: tuple[str, ...] = ()):
        self.num_seeds, self.logs, self.claim, self.bar = variants[0].cfg.num_seeds, [], None, None
        self.dir = Path(run_dir) if run_dir is not None and sweep_cfg is not None else None
        try:
            if self.dir is not None:
                self.claim = RunDir(self.dir, continuing)  # refuses a directory in use or already holding a run or sweep
                save_config(sweep_cfg, self.dir / SWEEP_CONFIG)
            for variant in variants:
                where = run_dir if run_dir is None or self.dir is None else self.dir / variant.name
                self.logs.append(RunLog(where, variant.cfg, continuing, episode_info))
        except BaseException:
            self.close()
            raise

    def _part(self, tree, variant: int):
        return tree if len(self.logs) == 1 else _lanes(tree, variant, self.num_seeds)

    def episodes(self, start_step: int, episodes) -> None:
        for i, log in enumerate(self.logs):
            log.episodes(start_step, self._part(episodes, i))

    def updates(self, step: int, metrics: dict) -> None:
        for i, log in enumerate(self.logs):
            log.updates(step, self._part(metrics, i))

    def evals(self, step: int, returns: np.ndarray) -> None:
        for i, log in enumerate(self.logs):
            log.evals(step, self._part(returns, i))

    def videos(self, step: int, recorded: list) -> None:
        """One video per variant, of its seed 0."""
        for log, video in zip(self.logs, recorded):
            log.video(step, video)

    def carry_over(self, histories: list[dict]) -> None:
        for log, history in zip(self.logs, histories):
            log.carry_over(history)

    @property
    def episode_limit(self):
        return self.logs[0].episode_limit

    @episode_limit.setter
    def episode_limit(self, value) -> None:
        for log in self.logs:
            log.episode_limit = value

    def start(self, step: int, total: int, show: bool) -> None:
        if len(self.logs) == 1:
            self.logs[0].start(step, total, show)
        elif show:
            from tqdm import tqdm

            cfg = self.logs[0].cfg
            self.bar = tqdm(total=total, initial=step, desc=f"{cfg.env.name}/{cfg.algo.name} × {len(self.logs)}",
                            unit="step", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
            self._last_step = step

    def progress(self, step: int, timing: dict) -> None:
        if len(self.logs) == 1:
            self.logs[0].progress(step, timing)
            return
        rate = timing["train_env_steps"] / max(timing["train_seconds"], 1e-9)
        for log in self.logs:  # each variant's logger: its share of the lanes' env-steps/s, as in its summary.json
            log.log_rate(step, rate / len(self.logs))
        if self.bar is None:
            return
        self.bar.update(step - self._last_step)
        self._last_step = step
        recent = " ".join(f"{np.mean(log.recent_returns()):.1f}" for log in self.logs)
        self.bar.set_postfix_str(f"{rate:,.0f} env-steps/s (all lanes) | return, last {RECENT} eps, mean over seeds, "
                                 f"per variant: {recent}")

    def summary(self, step: int, timing: dict) -> list[dict]:
        """Each variant's summary.json (its env-steps/s: its own share of the sweep's), and the sweep's sweep.json."""
        share = {**timing, "train_env_steps": timing["train_env_steps"] / len(self.logs)}
        summaries = [log.summary(step, share) for log in self.logs]
        if self.dir is not None:
            cfg = self.logs[0].cfg
            (self.dir / SWEEP_SUMMARY).write_text(json.dumps({
                "env": cfg.env.name, "algo": cfg.algo.name, "variants": [log.dir.name for log in self.logs],
                "num_seeds": cfg.num_seeds, "lanes": len(self.logs) * cfg.num_seeds, "env_steps_per_seed": step,
                "env_steps_per_second": timing["train_env_steps"] / max(timing["train_seconds"], 1e-9),
                "compile_seconds": timing["compile_seconds"], "train_seconds": timing["train_seconds"],
            }, indent=1))
        return summaries

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        for log in self.logs:
            log.close()
        if self.claim is not None:
            self.claim.release()


def save_config(cfg: DictConfig, path: Path) -> None:
    """Write a config file atomically: a crash leaves the old one or the new one, never half of one."""
    tmp = path.with_name(path.name + ".tmp")
    OmegaConf.save(cfg, tmp, resolve=True)
    os.replace(tmp, path)


def read_history(old_dir: str | Path, upto_step: int) -> dict[str, list[dict]]:
    """An earlier run's rows up to the checkpoint a resumed run starts from, by file name."""
    history = {}
    for name in ("metrics.csv", "eval.csv", "updates.csv"):
        path = Path(old_dir) / name
        if path.is_file():
            history[name] = [r for r in _saved_rows(path) if r["step"] <= upto_step]
    return history


def _saved_rows(path: Path) -> list[dict]:
    """The rows of an earlier run's CSV file, without a last row cut short by a crash or a full disk.

    Rows are written whole and end in a newline, so text after the last newline is
    a cut row (e.g. "...\n17" from "17310,1,..."): it is dropped. It lies past the
    checkpoint being resumed from anyway, since rows are written before each checkpoint.
    """
    lines = path.read_text().split("\n")[:-1]
    rows = []
    for number, row in enumerate(csv.DictReader(lines), start=2):
        try:
            if None in row or None in row.values():
                raise ValueError("wrong number of fields")
            rows.append({k: _number(v) for k, v in row.items()})
        except ValueError as err:
            raise ConfigError(f"{path} is damaged at line {number} ({err}); it cannot be carried over.") from None
    return rows


def _number(text: str):
    value = float(text)
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value
