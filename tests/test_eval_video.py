"""eval_video=true: a GIF of seed 0's first greedy episode at every evaluation, in videos/ and in TensorBoard, and not
one training number changed. The runs are conftest's `cartpole_dqn_runs` (the same run without and with videos).
"""

from __future__ import annotations

import hashlib

import imageio.v3 as iio
import jax
import numpy as np
import pytest

from possjax import ConfigError, compose_config, envs, load_policy, train
from possjax.experiments import evaluate
from possjax.train import load_run

STEPS = (5000, 10000, 15000)  # the evaluations


def test_videos_change_no_training_number(cartpole_dqn_runs):
    plain, video = cartpole_dqn_runs["plain"], cartpole_dqn_runs["video"]
    for name in ("metrics.csv", "eval.csv", "updates.csv"):
        assert (plain / name).read_bytes() == (video / name).read_bytes(), name
    for a, b in zip(jax.tree.leaves(load_run(plain)[2]), jax.tree.leaves(load_run(video)[2])):
        np.testing.assert_array_equal(a, b)  # the last checkpoint, every leaf
    assert not (plain / "videos").exists()


def test_each_evaluation_has_a_gif_of_its_first_episode(cartpole_dqn_runs):
    run = cartpole_dqn_runs["video"]
    assert {p.name for p in (run / "videos").iterdir()} == {f"step_{step}.gif" for step in STEPS}
    # The last evaluation's first episode, played again from the checkpoint of that step: its length is the video's.
    _, step, state, programs = load_run(run)
    env, params = envs.make("cartpole")
    _, lengths = evaluate.possjax_episodes(load_policy(run, seed=0), env, params,
                                           programs.loop.eval_keys(state.eval_key[0], step))
    frames = iio.imread(run / "videos" / f"step_{step}.gif", index=None)
    assert frames.shape == (lengths[0], 400, 600, 3) and frames.dtype == np.uint8
    assert lengths[0] > 100  # a long episode: hundreds of frames, none merged away
    assert len({hashlib.sha256(frame).digest() for frame in frames}) == len(frames)


def test_tensorboard_holds_the_same_gifs(cartpole_dqn_runs):
    pytest.importorskip("tensorboard", reason="the event reader: pip install 'possjax[tensorboard]'")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = cartpole_dqn_runs["video"]
    events = EventAccumulator(str(run / "tensorboard" / "seed_0"), size_guidance={"images": 0})
    events.Reload()
    images = events.Images("eval/video")
    assert [image.step for image in images] == list(STEPS)
    for image in images:
        gif = (run / "videos" / f"step_{image.step}.gif").read_bytes()
        assert image.encoded_image_string == gif and (image.width, image.height) == (600, 400)
        assert len(iio.imread(gif, index=None)) >= 9  # CartPole's shortest episode
    for seed in (1, 2):  # seed 0's video only
        other = EventAccumulator(str(run / "tensorboard" / f"seed_{seed}"))
        other.Reload()
        assert not other.Tags()["images"]


@pytest.mark.parametrize("overrides, message", [
    (["env=two_state", "algo=atomic"],
     r"^eval_video=true needs an env with a renderer, and env=two_state has none; the envs that render: cartpole, "
     r"half_cheetah, hopper, lunar_lander, sparse_cartpole, .*walker2d\.$"),
    (["eval_every=0"], r"^eval_video=true records an episode of each evaluation, and eval_every=0 runs none"),
])
def test_eval_video_is_refused_where_there_is_nothing_to_record(overrides, message, tmp_path):
    with pytest.raises(ConfigError, match=message):
        train(None, compose_config(["eval_video=true", *overrides]), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
