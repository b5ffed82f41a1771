"""logger=tensorboard and logger=wandb: what they hold is what the CSVs hold, and resume stays bit-exact.

The runs use tests/test_train.py's SMALL config and this file runs right after it (test_train_*), so they reuse its
compiled programs: no compile of their own.
"""

import csv
import json
import socket
import struct
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import chex
import jax
import numpy as np
import pytest
from omegaconf import OmegaConf

from possjax import ConfigError, compose_config, loggers, train

SMALL = ["env=cartpole", "algo=dqn", "log_every=1000", "eval_every=2000", "eval_episodes=2",
         "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64"]
TABLES = {"train": "metrics.csv", "eval": "eval.csv", "update": "updates.csv"}


def csv_series(run_dir: Path) -> dict[tuple[str, int], list[tuple[int, float]]]:
    """{(tag, seed): [(step, value), ...]} from a run's CSV files, tags named as the loggers name them."""
    series = {}
    for table, name in TABLES.items():
        if not (run_dir / name).exists():  # eval_every=0: no eval.csv
            continue
        with (run_dir / name).open() as f:
            for row in csv.DictReader(f):
                for column, value in row.items():
                    if column not in ("step", "seed"):
                        series.setdefault((f"{table}/{column}", int(row["seed"])), []).append(
                            (int(row["step"]), float(value)))
    return series


def tensorboard_series(run_dir: Path, num_seeds: int) -> dict[tuple[str, int], list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    series = {}
    for seed in range(num_seeds):
        events = EventAccumulator(str(run_dir / "tensorboard" / f"seed_{seed}"), size_guidance={"scalars": 0})
        events.Reload()
        for tag in events.Tags()["scalars"]:
            series[tag, seed] = [(e.step, e.value) for e in events.Scalars(tag)]
    return series


def as_float32(series):
    return {k: [(s, float(np.float32(v))) for s, v in points] for k, points in series.items()}


@pytest.fixture(scope="module")
def tensorboard_runs(tmp_path_factory):
    """3000 steps in one go with logger=tensorboard; and 2000 steps with csv, resumed to 3000 with tensorboard."""
    pytest.importorskip("tensorboard", reason="the event reader: pip install 'possjax[tensorboard]'")
    root = tmp_path_factory.mktemp("tensorboard")
    full = train(jax.random.PRNGKey(7), compose_config(SMALL + ["total_steps=3000", "logger=tensorboard"]),
                 root / "full", progress=False)
    train(jax.random.PRNGKey(7), compose_config(SMALL + ["total_steps=2000"]), root / "half", progress=False)
    resumed = train(None, compose_config([f"resume={root / 'half'}", "total_steps=3000", "logger=tensorboard"]),
                    root / "resumed", progress=False)
    return root, full, resumed


def test_tensorboard_events_equal_the_csv_rows_and_resume_stays_bit_exact(tensorboard_runs):
    root, full, resumed = tensorboard_runs
    chex.assert_trees_all_equal(full.state, resumed.state, strict=True)  # a logger changes nothing of the run
    for name in TABLES.values():
        assert (root / "full" / name).read_text() == (root / "resumed" / name).read_text(), name
    assert not (root / "half" / "tensorboard").exists()  # logger=csv: the CSVs only

    for run in ("full", "resumed"):  # the resumed run's events include the rows it carried over
        expected = as_float32(csv_series(root / run))
        events = tensorboard_series(root / run, 3)
        assert events == expected, run
    tags = {tag for tag, _ in events}
    assert {"train/episode_return", "train/episode_length", "eval/mean_return", "update/loss", "update/q_mean"} <= tags
    assert len(events["train/episode_return", 0]) == int((full.episodes["seed"] == 0).sum()) > 50

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    speed = EventAccumulator(str(root / "full" / "tensorboard"))
    speed.Reload()
    points = speed.Scalars("perf/env_steps_per_second")
    assert [p.step for p in points] == [1000, 2000, 3000]  # after every chunk
    assert points[-1].value == pytest.approx(full.summary["env_steps_per_second"], rel=1e-6)


def test_tensorboard_serves_the_run_directory(tensorboard_runs):
    """`tensorboard --logdir RUN_DIR` lists the run's scalars and serves their values."""
    root, full, _ = tensorboard_runs
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "tensorboard.main", "--logdir", str(root / "full"),
                               "--host", "127.0.0.1", "--port", str(port), "--load_fast", "false"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        url = f"http://127.0.0.1:{port}/data/plugin/scalars"
        deadline, tags = time.monotonic() + 60, None
        while time.monotonic() < deadline and server.poll() is None:
            try:
                tags = json.load(urllib.request.urlopen(f"{url}/tags", timeout=5))
                if "tensorboard/seed_2" in tags:
                    break
            except OSError:
                pass
            time.sleep(0.5)
        assert tags is not None, server.stderr.read().decode() if server.poll() is not None else "no answer"
        assert set(tags) == {"tensorboard", "tensorboard/seed_0", "tensorboard/seed_1", "tensorboard/seed_2"}
        assert {"train/episode_return", "eval/mean_return", "update/loss"} <= set(tags["tensorboard/seed_1"])
        query = urllib.parse.urlencode({"run": "tensorboard/seed_1", "tag": "train/episode_return"})
        served = json.load(urllib.request.urlopen(f"{url}/scalars?{query}", timeout=5))  # [wall_time, step, value]
        returns = full.episodes["episode_return"][full.episodes["seed"] == 1]
        assert [v for _, _, v in served] == pytest.approx(returns.tolist())
    finally:
        server.terminate()
        server.wait(timeout=30)


def wandb_records(path: Path):
    """The records of an offline W&B run file (run-<id>.wandb): a LevelDB-style log of protobuf records after a
    7-byte header, in 32 KiB blocks, each record piece with a 7-byte header (crc, length, type: 1 full, 2-4 parts)."""
    from wandb.proto import wandb_internal_pb2

    data, block = path.read_bytes(), 32768
    assert data[:4] == b":W&B"
    pos, pieces = 7, []
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if kind == 0:  # zero padding to the end of the block
            pos += block - pos % block
            continue
        pieces.append(data[pos + 7:pos + 7 + length])
        pos += 7 + length
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(b"".join(pieces))
            pieces = []
            yield record


def test_wandb_offline_run_holds_the_config_and_each_seeds_series(tensorboard_runs, tmp_path, monkeypatch):
    pytest.importorskip("wandb", reason="pip install 'possjax[wandb]'")
    monkeypatch.setenv("WANDB_MODE", "offline")  # no network, no credentials
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    for name in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(name, str(tmp_path / name.lower()))
    cfg = compose_config(SMALL + ["total_steps=3000", "logger=wandb", "logger.group=tests"])
    result = train(jax.random.PRNGKey(7), cfg, tmp_path / "run", progress=False)

    (run_file,) = (tmp_path / "run" / "wandb").glob("offline-run-*/run-*.wandb")  # one W&B run per possjax run
    deadline, records = time.monotonic() + 30, []
    while not any(r.HasField("exit") for r in records):  # W&B's own process may still write the last records
        assert time.monotonic() < deadline, "the W&B run file never got its exit record"
        time.sleep(0.2)
        records = list(wandb_records(run_file))
    (run,) = [r.run for r in records if r.HasField("run")]
    assert run.display_name == "cartpole-dqn/run" and run.project == "possjax" and run.run_group == "tests"
    logged = {item.key: json.loads(item.value_json) for item in run.config.update if item.key != "_wandb"}
    assert logged == OmegaConf.to_container(cfg, resolve=True)  # the resolved config

    series, speed = {}, []
    for record in records:
        if record.HasField("history"):
            row = {item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in record.history.item}
            for key, value in row.items():
                if key.startswith(tuple(f"{t}/" for t in TABLES)):
                    tag, seed = key.rsplit("/seed_", 1)
                    series.setdefault((tag, int(seed)), []).append((row["env_step"], value))
                elif key == "perf/env_steps_per_second":
                    speed.append((row["env_step"], value))
    root, full, _ = tensorboard_runs
    expected = csv_series(tmp_path / "run")
    assert expected == csv_series(root / "full")  # the same run as logger=tensorboard's
    for key in [k for k in expected if k[0].startswith("train/")]:  # episodes: per-seed means over log_every windows
        windows = {}
        for step, value in expected.pop(key):
            windows.setdefault((step - 1) // 1000 * 1000 + 1000, []).append(value)
        expected[key] = [(end, pytest.approx(np.mean(v), rel=1e-12)) for end, v in sorted(windows.items())]
        expected["train/episodes", key[1]] = [(end, len(v)) for end, v in sorted(windows.items())]
    assert series == expected  # eval and update rows exact: W&B keeps float64
    assert [s for s, _ in speed] == [1000, 2000, 3000]
    summary = {item.key: json.loads(item.value_json) for r in records if r.HasField("summary") for item in r.summary.update}
    assert summary["mean_return_mean"] == result.summary["mean_return_mean"]


def test_wandb_is_offline_without_credentials(tmp_path, monkeypatch):
    for name in ("WANDB_MODE", "WANDB_API_KEY", "WANDB_IDENTITY_TOKEN_FILE", "WANDB_BASE_URL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "netrc"))
    assert loggers.wandb_mode(None) == "offline"  # no ~/.netrc entry either
    (tmp_path / "netrc").write_text("machine api.wandb.ai\n  login user\n  password 0123456789abcdef\n")
    assert loggers.wandb_mode(None) is None  # credentials: W&B's own choice (online)
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert loggers.wandb_mode(None) is None  # W&B reads WANDB_MODE itself
    assert loggers.wandb_mode("offline") == "offline"


@pytest.mark.parametrize("overrides, message", [
    (["logger.name=mlflow"], r"^logger=mlflow is not a logger; choose one of csv, tensorboard, wandb\.$"),
    (["logger=wandb", "logger.mode=online_please"], r"^logger\.mode=online_please is not a W&B mode"),
])
def test_bad_logger_is_refused_before_anything_runs(overrides, message, tmp_path):
    with pytest.raises(ConfigError, match=message):
        train(jax.random.PRNGKey(0), compose_config(SMALL + overrides), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_missing_logger_package_is_refused(monkeypatch):
    real = loggers.importlib.util.find_spec
    monkeypatch.setattr(loggers.importlib.util, "find_spec", lambda name: None if name == "wandb" else real(name))
    with pytest.raises(ConfigError, match=r"logger=wandb needs the wandb package: pip install 'possjax\[wandb\]'"):
        loggers.check(compose_config(["logger=wandb"]))


def test_resume_may_change_the_logger_but_nothing_else(tensorboard_runs):
    root, _, _ = tensorboard_runs
    cfg = compose_config([f"resume={root / 'half'}", "logger.project=other", "logger=wandb", "total_steps=4000"])
    assert cfg.logger.name == "wandb" and cfg.logger.project == "other"  # the group first, then its keys
    with pytest.raises(ConfigError, match="logger=nope is not a logger"):
        compose_config([f"resume={root / 'half'}", "logger=nope"])
