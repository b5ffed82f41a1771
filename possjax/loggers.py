"""Where a run's metrics go besides its CSV files (`logger=`): TensorBoard event files or a W&B run.

The CSV files are always written: resume and the plots read them. A logger gets the
same rows as the CSVs, as they are written (a resumed run's carried-over rows
included), so a dashboard shows what the files hold (W&B: the episodes as means
over windows, see WandB), plus the env-steps/s after every chunk. Rows come per table: "train" (metrics.csv: episode_return,
episode_length), "eval" (eval.csv: mean_return) and "update" (updates.csv: the
agent's metrics); each row has its env step and seed. A run without a run
directory (`train(..., run_dir=None)`) writes nothing, to a logger neither.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
import netrc
import os
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
from omegaconf import DictConfig, OmegaConf

from possjax.types import ConfigError

NAMES = ("csv", "tensorboard", "wandb")
PACKAGES = {"tensorboard": ("tensorboardX", "tensorboardX"), "wandb": ("wandb", "'possjax[wandb]'")}
WANDB_MODES = ("online", "offline", "disabled")


def name_of(cfg: DictConfig) -> str:
    """The run's logger (configs saved before loggers existed have none: csv)."""
    return OmegaConf.select(cfg, "logger.name", default=None) or "csv"


def check(cfg: DictConfig) -> None:
    """Raise ConfigError for an unknown logger, a W&B mode W&B does not have, or a logger whose package is missing."""
    name = name_of(cfg)
    if name not in NAMES:
        raise ConfigError(f"logger={name} is not a logger; choose one of {', '.join(NAMES)}.")
    if name == "wandb" and cfg.logger.get("mode") not in (None, *WANDB_MODES):
        raise ConfigError(f"logger.mode={cfg.logger.mode} is not a W&B mode; choose one of {', '.join(WANDB_MODES)} "
                          "or null (online with W&B credentials, offline without).")
    if name in PACKAGES and importlib.util.find_spec(PACKAGES[name][0]) is None:
        raise ConfigError(f"logger={name} needs the {PACKAGES[name][0]} package: pip install {PACKAGES[name][1]}.")


def make(cfg: DictConfig, run_dir: Path):
    """The run's logger besides the CSVs, or None (logger=csv)."""
    name = name_of(cfg)
    if name == "tensorboard":
        return TensorBoard(run_dir, cfg.num_seeds)
    if name == "wandb":
        return WandB(run_dir, cfg)
    return None


class TensorBoard:
    """Event files under RUN_DIR/tensorboard/: one TensorBoard run per seed (seed_<i>/, so each chart overlays the
    seeds) with tags train/episode_return, train/episode_length, eval/mean_return and update/<metric>, against the
    env step per seed (and with eval_video=true the evaluation's video, eval/video, an image summary of a GIF); the run's env-steps/s (all seeds together) in tensorboard/ itself, as perf/env_steps_per_second."""

    def __init__(self, run_dir: Path, num_seeds: int):
        from tensorboardX import FileWriter
        from tensorboardX.proto.summary_pb2 import Summary

        root = Path(run_dir) / "tensorboard"
        self.run = FileWriter(str(root))
        self.seeds = [FileWriter(str(root / f"seed_{s}")) for s in range(num_seeds)]
        self.Summary = Summary

    def rows(self, table: str, rows: list[dict]) -> None:
        # One event per row holding all its values: a thousand episodes cost a thousand events, not two thousand
        # (each event costs ~0.1 ms of Python; SummaryWriter.add_scalar writes one per value).
        for row in rows:
            values = [self.Summary.Value(tag=f"{table}/{name}", simple_value=value) for name, value in row.items()
                      if name not in ("step", "seed")]
            self.seeds[int(row["seed"])].add_summary(self.Summary(value=values), int(row["step"]))

    def scalar(self, name: str, value: float, step: int) -> None:
        self.run.add_summary(self.Summary(value=[self.Summary.Value(tag=name, simple_value=value)]), step)

    def video(self, name: str, video, path: Path, seed: int, step: int) -> None:
        # The record SummaryWriter.add_video writes: an image summary holding the encoded GIF (add_video encodes
        # its frames with moviepy, which possjax does not need; the GIF is made already).
        image = self.Summary.Image(height=video.height, width=video.width, colorspace=3, encoded_image_string=video.gif)
        self.seeds[seed].add_summary(self.Summary(value=[self.Summary.Value(tag=name, image=image)]), step)

    def summary(self, summary: dict) -> None:
        pass  # the summary's numbers are the last points of the curves

    def flush(self) -> None:
        for writer in (self.run, *self.seeds):
            writer.flush()

    def close(self, failed: bool = False) -> None:
        for writer in (self.run, *self.seeds):
            writer.close()


class WandB:
    """One W&B run per possjax run, its files in RUN_DIR/wandb/, the resolved config as its config, summary.json as its
    summary. Each seed is its own series, `<table>/<metric>/seed_<i>`, against the x-axis `env_step` (env steps per
    seed): eval/mean_return and update/<metric> row by row; perf/env_steps_per_second (all seeds) after every chunk;
    with eval_video=true the evaluation's GIF as a wandb.Video, eval/video/seed_<i>.

    Episodes are many and a W&B row is dear: one per episode took 2.4 s of this process's CPU and 1.3 s of W&B's for
    the 4,477 episodes of a 100k-step StochasticCartPole run that trains in 17 s. So they go as per-seed means over
    windows of `log_every` env steps, at each window's end:
    train/episode_return/seed_<i>, train/episode_length/seed_<i> and train/episodes/seed_<i> (how many ended there).
    Windows are fixed in env steps, so a resumed run's carried-over episodes fill them as the first run did.
    metrics.csv (and logger=tensorboard) keep every episode.
    """

    def __init__(self, run_dir: Path, cfg: DictConfig):
        import wandb

        settings = cfg.logger
        self.run = wandb.init(
            project=settings.get("project"), entity=settings.get("entity"), group=settings.get("group"),
            name=f"{cfg.env.name}-{cfg.algo.name}/{Path(run_dir).name}", dir=str(run_dir),
            config=OmegaConf.to_container(cfg, resolve=True), mode=wandb_mode(settings.get("mode")),
            reinit="create_new")
        self.run.define_metric("env_step")
        self.run.define_metric("*", step_metric="env_step")
        self.window = cfg.log_every
        self.episodes = {}  # window end -> seed -> [(return, length), ...], until the window is complete

    def rows(self, table: str, rows: list[dict]) -> None:
        if table == "train":
            for row in rows:
                end = (int(row["step"]) - 1) // self.window * self.window + self.window
                self.episodes.setdefault(end, {}).setdefault(int(row["seed"]), []).append(
                    (row["episode_return"], row["episode_length"]))
            return
        for step, same_step in itertools.groupby(rows, key=lambda row: int(row["step"])):  # one W&B row per env step
            data = {"env_step": step}
            for row in same_step:
                data.update({f"{table}/{name}/seed_{int(row['seed'])}": value for name, value in row.items()
                             if name not in ("step", "seed")})
            self.run.log(data)

    def scalar(self, name: str, value: float, step: int) -> None:
        self._log_episodes(upto=step)  # the windows that are complete by now
        self.run.log({"env_step": step, name: value})

    def video(self, name: str, video, path: Path, seed: int, step: int) -> None:
        import wandb

        self.run.log({"env_step": step, f"{name}/seed_{seed}": wandb.Video(str(path), format="gif")})

    def _log_episodes(self, upto: float) -> None:
        for end in sorted(e for e in self.episodes if e <= upto):
            data = {"env_step": end}
            for seed, episodes in sorted(self.episodes.pop(end).items()):
                returns, lengths = zip(*episodes)
                data.update({f"train/episode_return/seed_{seed}": float(np.mean(returns)),
                             f"train/episode_length/seed_{seed}": float(np.mean(lengths)),
                             f"train/episodes/seed_{seed}": len(episodes)})
            self.run.log(data)

    def summary(self, summary: dict) -> None:
        self.run.summary.update(summary)

    def flush(self) -> None:
        pass  # W&B's own process streams the rows

    def close(self, failed: bool = False) -> None:
        self._log_episodes(upto=math.inf)  # the last window, if the run ended inside it
        self.run.finish(exit_code=1 if failed else 0)  # a stopped run shows as failed in W&B


def wandb_mode(mode: str | None) -> str | None:
    """`logger.mode`, or for null: W&B's own choice (WANDB_MODE, else online) when WANDB_MODE or W&B credentials
    are set, offline otherwise (a run never waits on a login prompt or a network it cannot reach)."""
    if mode is not None or os.environ.get("WANDB_MODE"):
        return mode
    return None if _wandb_credentials() else "offline"


def _wandb_credentials() -> bool:
    """An API key in the environment or in ~/.netrc (where `wandb login` stores it), or an identity token file."""
    if os.environ.get("WANDB_API_KEY") or os.environ.get("WANDB_IDENTITY_TOKEN_FILE"):
        return True
    host = urlparse(os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")).hostname
    try:
        return netrc.netrc(os.environ.get("NETRC")).authenticators(host) is not None
    except (OSError, netrc.NetrcParseError):
        return False
