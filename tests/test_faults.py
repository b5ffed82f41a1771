"""Nothing lost, nothing silently wrong: faults and bad input, as a user meets them.

Each test reproduces one way a run used to lose data, give other numbers or
print a traceback. In-process runs share test_train.py's small DQN config, so
its programs compile once per test session; the CLI cases run real processes.
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from possjax import ConfigError, checkpoint, compose_config, train
from possjax.checkpoint import CheckpointWarning

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["env=cartpole", "algo=dqn", "log_every=1000", "eval_every=2000", "eval_episodes=2",
         "algo.learning_starts=1000", "algo.buffer_size=5000", "algo.batch_size=64"]
PDQN = ["env=cartpole", "algo=pdqn", "log_every=1000", "eval_every=0", "algo.learning_starts=1000",
        "algo.buffer_size=2000", "algo.batch_size=32", "algo.hidden=32"]
HOPPER = ["env=hopper", "algo=ddpg", "num_seeds=2", "log_every=100", "eval_every=0", "algo.learning_starts=0",
          "algo.buffer_size=500", "algo.batch_size=16", "algo.hidden=16"]


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]


def assert_same_state(a, b):
    for x, y in zip(leaves(a), leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def read(path):
    with open(path) as f:
        return list(csv.reader(f))


def cli(*args, cwd=ROOT, **kwargs):
    """Run the CLI as a user would; returns the finished process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "experiments.run", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, **kwargs)


def messages(stderr: str) -> list[str]:
    """stderr without the progress bar."""
    return [line for line in stderr.replace("\r", "\n").splitlines() if line.strip() and "step/s" not in line
            and "%|" not in line]


def damage(checkpoint_path: Path, seed: int = 0) -> Path:
    """Write 200 random bytes into the largest file under state/, as a failing disk would."""
    largest = max((f for f in (checkpoint_path / "state").rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)
    data = bytearray(largest.read_bytes())
    start = len(data) // 3
    data[start:start + 200] = np.random.default_rng(seed).integers(0, 256, 200, dtype=np.uint8).tobytes()
    largest.write_bytes(bytes(data))
    return largest


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """An uninterrupted 6000-step DQN run and one that stopped at 4000 (checkpoints at 2000 and 4000)."""
    base = tmp_path_factory.mktemp("runs")
    full = train(jax.random.PRNGKey(7), compose_config(SMALL + ["total_steps=6000", "checkpoint_every=2000"]),
                 base / "full", progress=False)
    train(jax.random.PRNGKey(7), compose_config(SMALL + ["total_steps=4000", "checkpoint_every=2000"]),
          base / "half", progress=False)
    return base, full


def copy_of_half(runs, tmp_path) -> Path:
    base, _ = runs
    shutil.copytree(base / "half", tmp_path / "half")
    return tmp_path / "half"


def resume(run_dir, new_dir, total_steps=6000):
    return train(None, compose_config([f"resume={run_dir}", f"total_steps={total_steps}"]), new_dir, progress=False)


# --------------------------------------------------------------- checkpoints


def test_damaged_latest_checkpoint_falls_back_to_the_older_one_with_a_warning(runs, tmp_path):
    base, full = runs
    half = copy_of_half(runs, tmp_path)
    (_, older), (_, newest) = checkpoint.completed(half)
    damage(newest)
    with pytest.warns(CheckpointWarning, match=rf"checkpoint {newest} is damaged .*checksum.*older intact checkpoint "
                                               rf"{older}"):
        resumed = resume(half, tmp_path / "resumed")
    assert_same_state(full.state, resumed.state)  # from step 2000, bit for bit
    assert read(base / "full" / "metrics.csv") == read(tmp_path / "resumed" / "metrics.csv")


def test_every_checkpoint_damaged_is_refused_and_writes_nothing(runs, tmp_path):
    half = copy_of_half(runs, tmp_path)
    for _, path in checkpoint.completed(half):
        damage(path)
    with pytest.raises(ConfigError, match=r"every checkpoint of the run is damaged .*does not match its checksum"):
        resume(half, tmp_path / "new")
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("meta", ["", "{not json", '{"num_leaves": 3}'])
def test_unreadable_meta_json_is_an_incomplete_checkpoint(runs, tmp_path, meta):
    base, full = runs
    half = copy_of_half(runs, tmp_path)
    (path := checkpoint.completed(half)[-1][1] / checkpoint.META).write_text(meta)
    assert [s for s, _ in checkpoint.completed(half)] == [2000]
    resumed = resume(half, tmp_path / "resumed")
    assert_same_state(full.state, resumed.state)
    assert path.read_text() == meta  # the old run is left as it was


def test_metrics_row_cut_by_a_crash_is_dropped_on_resume(runs, tmp_path):
    base, full = runs
    half = copy_of_half(runs, tmp_path)
    with open(half / "metrics.csv", "a") as f:
        f.write("17")  # a row cut after its first characters, as a crash or a full disk leaves it
    resumed = resume(half, tmp_path / "resumed")
    assert_same_state(full.state, resumed.state)
    assert read(base / "full" / "metrics.csv") == read(tmp_path / "resumed" / "metrics.csv")


def test_resumed_run_killed_before_its_first_checkpoint_names_the_original(runs, tmp_path, monkeypatch):
    half = copy_of_half(runs, tmp_path)
    monkeypatch.setattr(checkpoint, "save", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        resume(half, tmp_path / "second")
    monkeypatch.undo()
    with pytest.raises(ConfigError, match=rf"no completed checkpoint .*That run continued {half}, whose checkpoints "
                                          rf"are still there: resume={half} instead"):
        resume(tmp_path / "second", tmp_path / "third")


def test_pdqn_resume_and_damaged_checkpoint(tmp_path):
    full = train(jax.random.PRNGKey(3), compose_config(PDQN + ["total_steps=3000", "checkpoint_every=1000"]),
                 tmp_path / "full", progress=False)
    train(jax.random.PRNGKey(3), compose_config(PDQN + ["total_steps=2500", "checkpoint_every=1000"]),
          tmp_path / "part", progress=False)  # checkpoints at 2000 and 2500 (the end)
    damage(checkpoint.completed(tmp_path / "part")[-1][1])
    with pytest.warns(CheckpointWarning, match="step_0000002500 is damaged"):
        resumed = resume(tmp_path / "part", tmp_path / "resumed", total_steps=3000)
    assert_same_state(full.state, resumed.state)


def test_mujoco_resume_and_damaged_checkpoint(tmp_path):
    """Hopper DDPG at tiny sizes (one compiled chunk): resume from the older checkpoint is bit-identical."""
    full = train(jax.random.PRNGKey(1), compose_config(HOPPER + ["total_steps=400", "checkpoint_every=200"]),
                 tmp_path / "full", progress=False)
    train(jax.random.PRNGKey(1), compose_config(HOPPER + ["total_steps=300", "checkpoint_every=200"]),
          tmp_path / "part", progress=False)  # checkpoints at 200 and 300
    damage(checkpoint.completed(tmp_path / "part")[-1][1])
    with pytest.warns(CheckpointWarning, match="step_0000000300 is damaged"):
        resumed = resume(tmp_path / "part", tmp_path / "resumed", total_steps=400)
    assert_same_state(full.state, resumed.state)
    assert read(tmp_path / "full" / "metrics.csv") == read(tmp_path / "resumed" / "metrics.csv")


# ------------------------------------------------------------- run directories


def test_two_runs_started_at_once_into_one_directory(runs, tmp_path):
    run_dir = tmp_path / "shared"
    args = [*SMALL, "total_steps=3000", "checkpoint_every=1000", f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-m", "experiments.run", *args], cwd=ROOT, env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    loser = next(err for p, (_, err) in zip(procs, outs) if p.returncode == 2)
    assert len(messages(loser)) == 1 and ("is in use by another run" in loser or "already holds a run" in loser)
    # The winner's files are its own: the same rows as the same config trained in this process.
    alone = train(jax.random.PRNGKey(0), compose_config(args[:-1]), tmp_path / "alone", progress=False)
    assert read(run_dir / "metrics.csv") == read(tmp_path / "alone" / "metrics.csv")
    assert_same_state(alone.state, checkpoint.restore(checkpoint.latest(run_dir)[1], alone.state))


def test_refused_run_leaves_an_existing_run_untouched(runs, tmp_path):
    base, _ = runs
    run_dir = tmp_path / "existing"
    shutil.copytree(base / "full", run_dir)
    before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    out = cli(*SMALL, "total_steps=2000", "algo.lr=0.01", f"hydra.run.dir={run_dir}")
    assert out.returncode == 2 and "already holds a run" in out.stderr
    after = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    assert after == before and not (run_dir / ".hydra").exists()


@pytest.mark.parametrize("override, message", [
    ("num_seeds=0", "num_seeds must be a positive integer, got 0."),
    ("num_seeds=abc", "num_seeds must be a positive integer, got 'abc'."),
    ("algo.hidden=-5", "algo.hidden must be a positive integer, got -5."),
    ("algo.lr=-1", "algo.lr must be a number > 0, got -1."),
    ("algo.gamma=1.5", "algo.gamma must be a number in [0, 1], got 1.5."),
])
def test_bad_values_get_one_line_and_leave_no_directory(tmp_path, override, message):
    out = cli("env=cartpole", override, cwd=tmp_path)
    assert out.returncode == 2
    assert messages(out.stderr) == [f"error: {message}"]
    assert list(tmp_path.iterdir()) == []  # no outputs/<env>-<algo>/<time>/, no .hydra, no run.log


ENVS = ("cartpole, deep_sea, deep_sea_stochastic, half_cheetah, hopper, lunar_lander, sparse_cartpole, sparse_half_cheetah, "
        "sparse_hopper, "
        "sparse_lunar_lander, sparse_walker2d, stochastic_cartpole, two_state, walker2d, or name one by gymnax/<id> "
        "(any gymnax env, e.g. gymnax/Acrobot-v1), brax/<name> (any brax env, e.g. brax/ant) or package.module:function "
        "(a function returning a possjax.envs.Environment)")
DQN_KEYS = ("activation, batch_size, buffer_size, conv_channels, epsilon, gamma, hidden, layers, lazy_rows, "
            "learning_starts, lr, max_grad_norm, name, tau, torso, train_every")


@pytest.mark.parametrize("args, message", [
    # Hydra's own refusals used to be 9-10 lines with exit code 1
    (["env=nonsense"], f"env=nonsense is not an environment; choose one of {ENVS}."),
    (["logger=nonsense"], "logger=nonsense is not a logger; choose one of csv, tensorboard, wandb."),
    (["protocol=nonsense"], "protocol=nonsense is not a protocol; choose one of paper, thesis_code."),
    (["--multirun", "env=cartpole,nonsense"], f"env=nonsense is not an environment; choose one of {ENVS}."),
    # Hydra refused this one, suggesting `+algo.nonexistent=3`, which then trained and ignored the key
    (["algo.nonexistent=3"], f"algo.nonexistent is not a config key of algo=dqn, so it would be ignored (a typo?); "
                             f"the keys there: {DQN_KEYS}."),
    (["+algo.nonexistent=3"], f"algo.nonexistent is not a config key of algo=dqn, so it would be ignored (a typo?); "
                              f"the keys there: {DQN_KEYS}."),
    (["+env.nonexistent=3"], "env.nonexistent is not a config key of env=cartpole, so it would be ignored (a typo?); "
                             "the keys there: name, time_limit."),
    # seeds were cut to 32 bits: 2**32 trained seed 0, and -1 seed 2**32 - 1
    (["seed=-1"], "seed must be an integer in [0, 2**64), got -1."),
    (["seed=99999999999999999999"], "seed must be an integer in [0, 2**64), got 99999999999999999999."),
    (["resume=/etc/hostname"], "resume=/etc/hostname is a file, not a run directory (one holding config.yaml and "
                               "checkpoints/)."),
    # a list of values without --multirun: Hydra's 6-line "Ambiguous value", naming an override not typed
    (["algo.lr=1e-3,3e-4"], "algo.lr=1e-3,3e-4 lists several values, but a run takes one: for a sweep in one "
                            "compiled program, sweep.algo.lr=[1e-3,3e-4]; for separate runs, --multirun "
                            "algo.lr=1e-3,3e-4."),
    (["sweep.algo.lr=1e-3,3e-4"], "sweep.algo.lr=1e-3,3e-4 lists several values, but a run takes one: for a sweep "
                                  "in one compiled program, sweep.algo.lr=[1e-3,3e-4]; for separate runs, --multirun "
                                  "algo.lr=1e-3,3e-4."),
    (["logger=csv,tensorboard"], "logger=csv,tensorboard lists several values, but a run takes one: for separate "
                                 "runs, --multirun logger=csv,tensorboard."),
])
def test_command_line_refusals_are_one_line(args, message):
    """What `main` checks before Hydra runs (and prints as `error: <message>`, exit code 2)."""
    from possjax.experiments.run import command_line_problem

    assert command_line_problem(args) == message


@pytest.mark.parametrize("args", [["env=nonsense"], ["+algo.nonexistent=3"]])  # Hydra's refusal, and possjax's
def test_hydra_and_possjax_refusals_from_the_cli(tmp_path, args):
    out = cli(*args, cwd=tmp_path)
    assert out.returncode == 2 and len(messages(out.stderr)) == 1, out.stderr
    assert messages(out.stderr)[0].startswith("error: ")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- inputs that used to be lost or silently wrong


def test_a_typed_key_trains_and_saves_the_same_run(runs, tmp_path):
    """`jax.random.key(7)` trained the whole run and then crashed at the final save."""
    base, full = runs
    typed = train(jax.random.key(7), compose_config(SMALL + ["total_steps=6000", "checkpoint_every=2000"]),
                  tmp_path / "typed", progress=False)
    assert_same_state(full.state, typed.state)  # the same numbers as PRNGKey(7)
    assert (tmp_path / "typed" / "summary.json").is_file()
    assert read(base / "full" / "metrics.csv") == read(tmp_path / "typed" / "metrics.csv")


@pytest.mark.parametrize("key, message", [
    ("0", "key must be a JAX PRNG key, jax.random.key(seed) or jax.random.PRNGKey(seed), or None (then the "
          "config's seed gives it); got str."),
    (0, "key must be a JAX PRNG key, jax.random.key(seed) or jax.random.PRNGKey(seed), or None (then the config's "
        "seed gives it); got int."),
])
def test_a_key_of_the_wrong_type_names_jax_random_key(key, message):
    with pytest.raises(TypeError) as err:
        train(key, compose_config(SMALL + ["total_steps=2000"]), progress=False)
    assert str(err.value) == message


def test_a_plain_dict_config_names_compose_config():
    with pytest.raises(TypeError, match=r"cfg must be a config from possjax.compose_config\(\[...overrides\]\) .*got "
                                        r"dict"):
        train(None, {"env": {"name": "cartpole"}, "algo": {"name": "dqn"}}, progress=False)


@pytest.mark.parametrize("override", ["algo.hidden=100000000", "algo.buffer_size=1000000000"])
def test_a_run_too_large_for_memory_is_refused_before_anything_is_made(tmp_path, override):
    """These used to claim the run directory and grow to 17 GB in 33 s, until the kernel killed the process."""
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=r"the run needs about [\d.]+ GiB .* but this machine has [\d.]+ GiB "
                                          r"available; lower algo.buffer_size"):
        train(None, compose_config(SMALL + ["total_steps=2000", override]), tmp_path / "run", progress=False)
    assert time.perf_counter() - start < 10 and not (tmp_path / "run").exists()


def test_seeds_use_all_64_bits_and_keep_the_keys_below_2_32():
    from possjax.train import seed_key

    for seed in (0, 5, 2**32 - 1):  # runs made before keep their numbers
        np.testing.assert_array_equal(seed_key(seed), jax.random.PRNGKey(seed))
    keys = {tuple(np.asarray(seed_key(s)).tolist()) for s in (0, 1, 2**32 - 1, 2**32, 2**32 + 1, 2**63, 2**64 - 1)}
    assert len(keys) == 7  # 2**32 used to be seed 0


def test_an_edited_config_yaml_is_refused_on_resume(runs, tmp_path):
    """gamma edited in config.yaml used to train on with 0.5, the record claiming 0.5 for the whole run."""
    half = copy_of_half(runs, tmp_path)
    text = (half / "config.yaml").read_text()
    assert "gamma: 0.99" in text
    (half / "config.yaml").write_text(text.replace("gamma: 0.99", "gamma: 0.5"))
    with pytest.raises(ConfigError, match=r"checkpoint .*step_0000004000 was trained with another config than its "
                                          r"run's config.yaml says \(algo.gamma: 0.99 -> 0.5\)"):
        resume(half, tmp_path / "new")
    assert not (tmp_path / "new").exists()


def test_checkpoints_without_a_config_record_still_resume(runs, tmp_path):
    """Checkpoints written before meta.json recorded the config resume as before, bit for bit."""
    base, full = runs
    half = copy_of_half(runs, tmp_path)
    for _, path in checkpoint.completed(half):
        meta = json.loads((path / checkpoint.META).read_text())
        del meta["config"], meta["config_sha256"]
        (path / checkpoint.META).write_text(json.dumps(meta))
    resumed = resume(half, tmp_path / "resumed")
    assert_same_state(full.state, resumed.state)


def test_a_finished_run_or_another_config_in_the_directory_is_refused(runs, tmp_path):
    base, _ = runs
    shutil.copytree(base / "full", tmp_path / "full")
    with pytest.raises(ConfigError, match=r"already holds this run, finished .*summary.json"):
        train(jax.random.PRNGKey(7), compose_config(SMALL + ["total_steps=6000", "checkpoint_every=2000"]),
              tmp_path / "full", progress=False)
    with pytest.raises(ConfigError, match=r"already holds a run of another config \(algo.lr 0.001 there, 0.01 here\)"):
        train(jax.random.PRNGKey(7), compose_config(SMALL + ["total_steps=6000", "algo.lr=0.01"]),
              tmp_path / "full", progress=False)


def test_damaged_resume_from_the_cli_writes_nothing(runs, tmp_path):
    half = copy_of_half(runs, tmp_path)
    for _, path in checkpoint.completed(half):
        damage(path)
    out = cli(f"resume={half}", "total_steps=6000", f"hydra.run.dir={tmp_path / 'new'}")
    assert out.returncode == 2 and messages(out.stderr)[0].startswith("error: resume=")
    assert not (tmp_path / "new").exists()


def test_cli_resume_takes_num_seeds_from_the_saved_run(tmp_path):
    """A 4-seed run resumed without repeating num_seeds=4 continues bit for bit (it diverged at step 17,310)."""
    args = [*SMALL, "num_seeds=4", "checkpoint_every=1000", "eval_every=0"]
    first = cli(*args, "total_steps=2000", f"hydra.run.dir={tmp_path / 'a'}")
    assert first.returncode == 0, first.stderr
    second = cli(f"resume={tmp_path / 'a'}", "total_steps=4000", f"hydra.run.dir={tmp_path / 'b'}")
    assert second.returncode == 0, second.stderr
    alone = train(jax.random.PRNGKey(0), compose_config(args + ["total_steps=4000"]), tmp_path / "alone",
                  progress=False)
    assert read(tmp_path / "b" / "metrics.csv") == read(tmp_path / "alone" / "metrics.csv")
    assert_same_state(alone.state, checkpoint.restore(checkpoint.latest(tmp_path / "b")[1], alone.state))


# ---------------------------------------------------------------- devices

API_RUN = """
import sys, numpy as np
{before}
import possjax
{after}
cfg = possjax.compose_config({overrides!r})
try:
    result = possjax.train(jax.random.PRNGKey(0), cfg, progress=False)
except possjax.ConfigError as err:
    print("refused:", err)
    sys.exit(3)
np.savez(sys.argv[1], *[np.asarray(x) for x in jax.tree.leaves(jax.device_get(result.state))])
"""


def test_numbers_do_not_depend_on_what_started_jax(tmp_path):
    """The API in a process whose JAX started (3 CPU devices) before `train` = the CLI (3) = this process (4)."""
    overrides = [*SMALL, "num_seeds=3", "total_steps=3000", "checkpoint_every=0"]
    script = API_RUN.format(before="import jax", after="jax.config.update('jax_num_cpu_devices', 3)\n"
                            "key = jax.random.PRNGKey(5); assert len(jax.devices()) == 3", overrides=overrides)
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path / "api.npz")], capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
    cli_run = cli(*overrides, f"hydra.run.dir={tmp_path / 'cli'}")
    assert cli_run.returncode == 0, cli_run.stderr
    here = train(jax.random.PRNGKey(0), compose_config(overrides), progress=False)  # this process: 4 devices
    api = np.load(tmp_path / "api.npz")
    for i, x in enumerate(leaves(here.state)):
        np.testing.assert_array_equal(api[f"arr_{i}"], x)
    assert_same_state(here.state, checkpoint.restore(checkpoint.latest(tmp_path / "cli")[1], here.state))


def test_jax_started_with_too_few_devices_is_refused_clearly(tmp_path):
    script = API_RUN.format(before="import jax\nkey = jax.random.PRNGKey(0)  # JAX starts with 1 CPU device",
                            after="", overrides=[*SMALL, "num_seeds=2", "total_steps=2000"])
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path / "x.npz")], capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode == 3, out.stderr
    assert ("num_seeds=2 needs one CPU device per seed, but JAX started with 1 CPU device, and a running JAX cannot "
            "add devices: start a new process and call possjax.devices.prepare_cpu(2)") in out.stdout


# --------------------------------------------------------- disks and signals


@pytest.fixture
def mount(tmp_path):
    """Mount a filesystem for a test (root only): mount('tmpfs', size) or mount('ro')."""
    points = []

    def make(kind, size="2m"):
        point = tmp_path / f"mnt{len(points)}"
        point.mkdir()
        if kind == "tmpfs":
            cmd = ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(point)]
        else:
            cmd = ["mount", "--bind", "-o", "ro", str(tmp_path), str(point)]
        if os.geteuid() != 0 or subprocess.run(cmd, capture_output=True).returncode != 0:
            pytest.skip("needs root and mount(8) to make a full or read-only filesystem")
        points.append(point)
        return point

    yield make
    for point in reversed(points):
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def test_full_disk_during_a_checkpoint(mount, tmp_path):
    disk = mount("tmpfs", "1600k")  # room for two checkpoints of this config, not three
    out = cli(*SMALL, "eval_every=0", "total_steps=6000", "checkpoint_every=1000", f"hydra.run.dir={disk / 'run'}")
    assert out.returncode == 1
    [message] = messages(out.stderr)
    assert message.startswith("error: the run could not write its files (No space left on device")
    step, path = checkpoint.latest(disk / "run")
    assert f"The latest intact checkpoint is {path} (step {step})" in message
    resumed = resume(disk / "run", tmp_path / "resumed", total_steps=step + 1000)
    assert resumed.summary["env_steps_per_seed"] == step + 1000


# A disk that fills while orbax writes (after the check for room: another writer took it), as the CLI meets it
# (its libraries quieted): 40 leaves, so several of orbax's writes are under way when the first one fails.
FILLS_UP = """
import sys, time, numpy as np
from possjax import checkpoint
from possjax.experiments import cli
cli.quiet_libraries()
checkpoint._check_space = lambda *args: None
state = [np.random.default_rng(i).random(20000, np.float32) for i in range(40)]  # incompressible
for step in (1000, 2000, 3000):
    try:
        checkpoint.save(sys.argv[1], step, state, {}, keep=2)
    except OSError as err:
        print(err.strerror)
time.sleep(0.5)  # orbax's writes still under way end after the save has failed
"""


def test_a_disk_that_fills_during_a_save_gives_one_line_with_the_whole_path(mount):
    """Before: the error's path was cut at 300 characters, mid-word, and tracebacks of "RuntimeError: Event loop
    is closed" from orbax's threads followed it (tens to hundreds of lines)."""
    disk = mount("tmpfs", "400k")
    out = subprocess.run([sys.executable, "-c", FILLS_UP, str(disk / "run")], capture_output=True, text=True,
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert out.returncode == 0 and out.stderr == "", out.stderr[-3000:]
    checkpoints = disk / "run" / "checkpoints"
    assert out.stdout.splitlines() == [f"No space left on device while writing checkpoint {checkpoints / f'step_{n:010d}'}"
                                       for n in (1000, 2000, 3000)]
    assert checkpoint.completed(disk / "run") == []  # no partial checkpoint passes for a complete one


def test_read_only_output_folder(mount):
    folder = mount("ro")
    out = cli(*SMALL, "total_steps=2000", f"hydra.run.dir={folder / 'run'}")
    assert out.returncode == 2  # a refused command line, as docs/guides/cli.md says (it was 1)
    assert messages(out.stderr) == [f"error: cannot write the run directory {folder / 'run'}: {folder} is not "
                                    "writable (or read-only)."]


@pytest.mark.parametrize("below", ["", "/x/y"])
def test_an_output_folder_at_or_below_a_file_is_one_line(tmp_path, capsys, below):
    """Hydra's 6-line traceback with exit code 1 before."""
    from possjax.experiments.run import OutputDirCheck

    (tmp_path / "afile").write_text("")
    with pytest.raises(SystemExit) as stop:
        OutputDirCheck._check(f"{tmp_path / 'afile'}{below}")
    where = "is" if not below else f"is below {tmp_path / 'afile'}, which is"
    assert stop.value.code == 2
    assert capsys.readouterr().err == (f"error: cannot make the run directory {tmp_path / 'afile'}{below}: it "
                                       f"{where} a file, not a folder.\n")


def test_ctrl_c_during_a_save_completes_it_and_says_which_checkpoint_is_intact(tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "experiments.run", *SMALL, "eval_every=0", "total_steps=10000000",
                             "algo.buffer_size=100000", "checkpoint_every=1000", f"hydra.run.dir={run_dir}"],
                            cwd=ROOT, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline, saving = time.time() + 240, None
    while saving is None and time.time() < deadline and proc.poll() is None:  # a save under way, after a first one
        written = sorted(checkpoint.checkpoint_dir(run_dir).glob("step_*"))
        complete = {path for _, path in checkpoint.completed(run_dir)}
        saving = next((p for p in written if p not in complete), None) if complete else None
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert saving is not None and proc.returncode == 130, err
    assert len(messages(err)) == 1, err
    [message] = messages(err)
    step, path = checkpoint.latest(run_dir)
    assert path == saving  # the save under way when Ctrl-C came was finished, not lost
    assert message == (f"interrupted. The latest intact checkpoint is {path} (step {step}); continue with: "
                       f"python -m experiments.run resume={run_dir}")


# ------------------------------------------------------------- what the libraries print, and what they download


def test_a_refusal_on_a_brax_env_is_one_line_and_leaves_no_file(tmp_path):
    """The refusal lists the envs algo=dqn runs on, so it builds every env, half_cheetah's MuJoCo model included.
    Before, around its one line: "Failed to import warp / mujoco_warp" (MJX, on stdout), brax's banner, and a
    MUJOCO_LOG.TXT in the current folder (MuJoCo's own warning handler, for half_cheetah.xml's settotalmass)."""
    out = cli("env=brax/ant", "algo=dqn", cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == "", out.stdout
    [line] = out.stderr.splitlines()
    assert line.startswith("error: algo=dqn needs a discrete action space, but env=brax/ant has a continuous")
    assert list(tmp_path.iterdir()) == []


def test_a_real_mujoco_warning_still_comes_through_and_writes_no_log_file(tmp_path, monkeypatch):
    import mujoco

    from possjax import envs

    monkeypatch.chdir(tmp_path)
    envs.make("hopper")  # MuJoCo's warnings handled from the first MuJoCo env on
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body>'
                                           '</worldbody></mujoco>')
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    with pytest.warns(RuntimeWarning, match=r"^MuJoCo: Nan, Inf or huge value in QPOS at DOF 0"):
        mujoco.mj_step(model, data)
    assert list(tmp_path.iterdir()) == []


# The CLI with MNIST's download failing as it does offline (gymnax keeps the files in a folder of the test's own)
OFFLINE = """
import socket, sys, urllib.error
import possjax  # first, as the CLI: JAX starts with one CPU device per seed
from gymnax.utils import load_mnist
load_mnist.load_mnist.__defaults__ = (sys.argv.pop(1),)
def offline(url, *args, **kwargs):
    raise urllib.error.URLError(socket.gaierror(-2, "Name or service not known"))
load_mnist.urlretrieve = offline
from possjax.experiments.run import main
main()
"""


def test_a_failed_download_is_named_in_one_line_and_leaves_no_directory(tmp_path):
    """Before: "the run could not write its files (<urlopen error ...>)", exit 1, and an empty run directory."""
    (tmp_path / "cwd").mkdir()
    out = subprocess.run([sys.executable, "-c", OFFLINE, str(tmp_path / "mnist"), "env=gymnax/MNISTBandit-bsuite",
                          "algo=dqn"], capture_output=True, text=True, cwd=tmp_path / "cwd",
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert out.returncode == 2
    assert messages(out.stderr) == [
        "error: env=gymnax/MNISTBandit-bsuite could not be made: downloading https://storage.googleapis.com/"
        "cvdf-datasets/mnist/train-images-idx3-ubyte.gz failed (Name or service not known); the env needs it once "
        "(it is kept on disk)."]
    assert list((tmp_path / "cwd").iterdir()) == []
