"""Videos of greedy evaluation episodes while training (`eval_video=true`).

At every evaluation (each `eval_every` env steps) seed 0 of the run (of each variant, in a sweep) plays the
first of that evaluation's greedy episodes again, in a compiled program that records the env state before
every step (`possjax.programs.Loop.record_seed`). The frames are rendered from those states afterwards, on the
host, with the env's own renderer (`possjax.envs.render`), one frame per env step, and written as
`RUN_DIR/videos/step_<N>.gif`; the logger gets the same GIF (TensorBoard, W&B). The program only reads the
training state, so a run's numbers are the same with and without videos.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import numpy as np
from omegaconf import DictConfig
from PIL import Image, ImageDraw, ImageFont

from possjax import envs
from possjax.types import ConfigError

FOLDER = "videos"
FPS = 50  # one frame per env step: real time for CartPole and LunarLander (0.02 s steps)
RENDER_BATCH = 100  # states rendered at a time: an RGB frame is dear (CartPole's 720 kB), its GIF palette image a third


def enabled(cfg: DictConfig) -> bool:
    return bool(cfg.get("eval_video", False))  # configs saved before the option have none


def check(cfg: DictConfig, env) -> None:
    """Refuse eval_video=true where there is nothing to record: no evaluations, or an env without a renderer."""
    if not enabled(cfg):
        return
    if not cfg.eval_every:
        raise ConfigError("eval_video=true records an episode of each evaluation, and eval_every=0 runs none; "
                          "set eval_every to the env steps between evaluations.")
    if not env.has_renderer:
        raise ConfigError(f"eval_video=true needs an env with a renderer, and env={cfg.env.name} has none; the envs "
                          f"that render: {', '.join(rendering_envs())}.")


def rendering_envs() -> list[str]:
    """The registered envs that have a renderer."""
    return [name for name, env in envs.built(envs.names()).items() if env.has_renderer]


def path_of(run_dir, step: int) -> Path:
    return Path(run_dir) / FOLDER / f"step_{step}.gif"


class Video(NamedTuple):
    """One episode as an animated GIF (looping, `FPS` frames per second)."""

    gif: bytes
    frames: int
    height: int
    width: int


class Recorder:
    """The evaluation episode of the first seed of each variant: `recorder(runner, hp, step)` -> one Video per
    variant, a frame per step of the episode."""

    def __init__(self, programs, num_variants: int, num_seeds: int, compiled: Callable):
        self.programs, self.compiled = programs, compiled  # compiled(name, lower): the run's compile-once cache
        self.lanes = [variant * num_seeds for variant in range(num_variants)]

    def __call__(self, runner, hp, step: int) -> list[Video]:
        env, params = self.programs.env, self.programs.loop.env_params
        videos = []
        for lane in self.lanes:
            agent, eval_key, lane_hp = jax.device_get(jax.tree.map(lambda x: x[lane], (runner.agent, runner.eval_key, hp)))
            record = self.compiled(("record",), lambda: self.programs.record.lower(agent, eval_key, step, lane_hp))
            _, _, states, running = jax.device_get(record(agent, eval_key, step, lane_hp))
            videos.append(video_of(env, jax.tree.map(lambda x: x[np.asarray(running)], states), params))
        return videos


def video_of(env, states, params, fps: float = FPS) -> Video:
    """The Video of T recorded states (a leading time axis), each frame marked with its step in the episode."""
    count, images = len(jax.tree.leaves(states)[0]), []
    for start in range(0, count, RENDER_BATCH):
        part = jax.tree.map(lambda x: x[start:start + RENDER_BATCH], states)
        # Fast octree: 2 ms a CartPole frame against the adaptive palette's 14 ms, colours off by a few levels.
        images += [_marked(frame, start + i).quantize(method=Image.Quantize.FASTOCTREE)
                   for i, frame in enumerate(env.render_frames(part, params))]
    out = io.BytesIO()
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return Video(out.getvalue(), len(images), images[0].height, images[0].width)


def _marked(frame: np.ndarray, t: int) -> Image.Image:
    """The frame with its step number in a corner: it tells the viewer where they are, and it keeps every frame
    of the GIF (Pillow merges identical consecutive frames, e.g. of a cart at rest, into one)."""
    image = Image.fromarray(np.asarray(frame, np.uint8))
    ImageDraw.Draw(image).text((6, 4), f"t = {t}", fill=(255, 255, 255), stroke_width=2, stroke_fill=(0, 0, 0),
                               font=ImageFont.load_default(14))
    return image
