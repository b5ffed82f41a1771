"""The one training loop every algorithm runs on: a Python loop over compiled chunks.

The compiled programs (init, chunk, evaluate) are `possjax.programs`. Here a Python loop
over chunks of env steps does progress, logging, NaN checks, evaluation and
checkpointing, never anything per env step: the schedule (`Schedule`), the budget
(`Budget`), where a run starts (`StartPoint`: fresh, resumed, or continued in place),
one chunk after another (`Training`), and the results (`TrainResult`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P
from omegaconf import DictConfig, OmegaConf

from possjax import agents
from possjax import checkpoint
from possjax import sweep
from possjax.types import ConfigError
from possjax import memory
from possjax import videos
from possjax.programs import MAX_EVAL_STEPS, PROGRAMS, ProgramCache, Programs, Runner, steps_per_block  # noqa: F401  (re-exported)
from possjax.config import (check_config, check_known_keys, check_record, check_resumable, differing_keys, experiment,
                            experiment_digest, load_saved_config)
from possjax.devices import check_devices, prepare_cpu, seed_mesh
from possjax.logs import SweepLog, read_history
from possjax.preemption import guarded, stop_signals
from possjax.rundir import holds_run
from possjax.sweep import Variant
from possjax.validation import check_values


class TrainingDiverged(RuntimeError):
    """A loss or parameter became NaN/inf; the run stopped before saving the bad state."""


@dataclasses.dataclass
class TrainResult:
    """What `train` returns: the final state and per-seed metrics as numpy arrays."""

    state: Runner  # every leaf has a leading seed axis (a sweep's variants: host arrays)
    # step, seed, episode_return, episode_length and the env's per-episode quantities (`EnvSpec.episode_info`):
    # one entry per finished episode
    episodes: dict[str, np.ndarray]
    evals: dict[str, np.ndarray]  # step, seed, mean_return
    updates: dict[str, np.ndarray]  # step, seed and the agent's metrics, averaged over each chunk
    summary: dict
    variant: dict = dataclasses.field(default_factory=dict)  # a sweep's variant: its values, e.g. {"algo.beta": 0.5}

    def returns(self, seed: int) -> np.ndarray:
        """Training-episode returns of one seed, in order."""
        return self.episodes["episode_return"][self.episodes["seed"] == seed]


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Env-step arithmetic of a run, all per seed."""

    steps_per_block: int  # plan_every if the agent plans, else train_every (`possjax.programs.steps_per_block`)
    warmup_steps: int  # collected before the first update, a whole number of blocks
    chunk_steps: int  # env steps per compiled chunk
    total_steps: int

    @classmethod
    def of(cls, cfg: DictConfig) -> "Schedule":
        """The schedule a run of `cfg` follows: a function of its config alone (no env, no agent is built)."""
        block = steps_per_block(agents.algo_config(cfg))
        warmup = math.ceil(cfg.algo.learning_starts / block) * block
        chunk = max(block, cfg.log_every // block * block)
        return cls(block, warmup, chunk, cfg.total_steps)

    @property
    def chunk_blocks(self) -> int:
        """Blocks per chunk: the size of the run's one compiled chunk program (`Programs.chunk`)."""
        return self.chunk_steps // self.steps_per_block


def seed_keys(key: jax.Array, num_seeds: int) -> jax.Array:
    """Distinct keys for the seeds of a run (seed i gets the i-th split of `key`)."""
    return jax.random.split(key, num_seeds)


def seed_key(seed: int) -> jax.Array:
    """The run's key for `cfg.seed`, all 64 bits of it: `PRNGKey(seed)` for seeds below 2**32 (whose runs keep
    their numbers), and a key of its own for every larger seed (PRNGKey would drop the high 32 bits)."""
    return jnp.array([seed >> 32, seed & 0xFFFFFFFF], jnp.uint32)


def _as_key(key) -> jax.Array | None:
    """`key` as the raw threefry key the loop carries (a typed `jax.random.key` becomes its data), or a TypeError."""
    if key is None:
        return None
    if isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != () or str(jax.random.key_impl(key)) != "threefry2x32":
            raise TypeError(f"key must be one threefry key, e.g. jax.random.key(0); got {key.shape} keys of "
                            f"{jax.random.key_impl(key)}.")
        return jax.random.key_data(key)
    if isinstance(key, (jax.Array, np.ndarray)) and key.shape == (2,) and key.dtype == np.uint32:
        return jnp.asarray(key)
    shown = f"an array of {key.dtype}{list(key.shape)}" if hasattr(key, "shape") else type(key).__name__
    raise TypeError(f"key must be a JAX PRNG key, jax.random.key(seed) or jax.random.PRNGKey(seed), or None (then "
                    f"the config's seed gives it); got {shown}.")


def _as_config(cfg) -> DictConfig:
    """A resolved copy of `cfg`, which must be a DictConfig such as compose_config builds."""
    if not isinstance(cfg, DictConfig):
        raise TypeError(f"cfg must be a config from possjax.compose_config([...overrides]) (an omegaconf DictConfig "
                        f"with every key); got {type(cfg).__name__}.")
    return OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))


def train(key: jax.Array | None, cfg: DictConfig, run_dir: str | Path | None = None,
          progress: bool = True) -> TrainResult:
    """Train `cfg.num_seeds` seeds of `cfg.algo` on `cfg.env` for `cfg.total_steps` env steps each
    (or, with `cfg.total_episodes`, until every seed has finished that many episodes).

    `key` seeds the run: `jax.random.key(seed)` or `jax.random.PRNGKey(seed)` (the same numbers), or None:
    the key of `cfg.seed` (`seed_key`). It is ignored when `cfg.resume` continues an earlier run, whose keys are
    in its checkpoint. With `run_dir`, the run writes config.yaml, metrics.csv, eval.csv, updates.csv,
    summary.json and checkpoints/ there (and videos/ with `cfg.eval_video`); without it nothing touches the disk. Everything is checked before
    `run_dir` is claimed (created and locked). A `run_dir` holding an unfinished run of the same config (a
    requeued job's) is continued in place from its latest checkpoint. SIGTERM, SIGUSR1 and SIGUSR2 stop a run
    with a `run_dir` after a checkpoint (`possjax.preemption`): `Preempted` is raised (before the training loop
    at once, with nothing saved).
    """
    key, cfg = _as_key(key), _as_config(cfg)
    if cfg.get("sweep"):
        raise ConfigError("cfg.sweep is set: a sweep trains several variants, so run it with possjax.train_sweep "
                          "(one TrainResult per variant).")
    with guarded(enabled=run_dir is not None):  # a stop signal before the loop: Preempted, nothing saved
        return _train(key, [Variant("", {}, cfg)], run_dir, progress)[0]


def train_sweep(key: jax.Array | None, cfg: DictConfig, run_dir: str | Path | None = None,
                progress: bool = True, points: dict[str, dict] | None = None) -> list[TrainResult]:
    """Train every variant of `cfg.sweep` in ONE compiled program: one TrainResult per variant, in grid order.

    `cfg.sweep` lists values of the algo's numeric hyperparameters, e.g. {"algo": {"beta": [0.25, 0.5]}} (the
    CLI's `sweep.algo.beta=[0.25,0.5]`); several keys make their grid. Keys that shape the program or pick its
    code path are refused (`possjax.sweep`). Every variant's seeds get the keys of a run alone with `key`, and
    its results are that run's (bit-identical on CPU, where each lane has its own device, as seeds do).
    With `run_dir`, each variant writes an ordinary run directory `run_dir/<i>-<key>=<value>/` (resumable
    alone), and `run_dir` holds sweep.yaml (what `resume=run_dir` continues: the whole sweep) and sweep.json.

    `points` replaces the grid by a list of named points, `{name: {"algo.KEY": value, ...}}` (every point the same
    keys; e.g. the trials a tuner's sampler proposed), trained alike, each in `run_dir/<name>/`, in the order
    given. A run_dir holding those points unfinished is continued in place by the same call (`resume=` re-reads a
    grid only).
    """
    key, cfg = _as_key(key), _as_config(cfg)
    variants = sweep.variants(cfg) if points is None else sweep.point_variants(cfg, points)
    with guarded(enabled=run_dir is not None):
        return _train(key, variants, run_dir, progress, sweep_cfg=cfg)


def _train(key, variants: list[Variant], run_dir, progress: bool, sweep_cfg: DictConfig | None = None,
           cache: ProgramCache = PROGRAMS):
    """The training loop of `variants` (configs that differ only in numeric hyperparameters) on
    len(variants) × num_seeds lanes; `sweep_cfg` is the sweep's own config (None: a single run). Its programs come
    from `cache`."""
    cfgs = [v.cfg for v in variants]
    cfg, lanes = cfgs[0], len(cfgs) * cfgs[0].num_seeds
    _check(cfgs, lanes, sweep_cfg)  # raises ConfigError before anything is compiled or written
    own = None if run_dir is None else unfinished_run(run_dir, variants, sweep_cfg)
    start = _start_point(variants, own, sweep_cfg)
    training = Training(cfgs, variants, cache.get(cfg, lanes), lanes)  # traced lazily: compiled below
    start = start._replace(histories=_without_unscheduled_last_eval(start, cfg, training.schedule.steps_per_block))
    runner = training.first_runner(key, start)
    log = SweepLog(run_dir, variants, sweep_cfg, continuing=own is not None,  # claims run_dir (refuses one in use)
                   episode_info=training.programs.env.spec.episode_info)
    try:
        if own is not None:
            for variant_log in log.logs:
                checkpoint.discard_after(variant_log.dir, start.step)  # past the point it continues from: made again
        log.carry_over(start.histories)
        runner, step = training.loop(runner, start, log, run_dir, progress)
        log.episode_limit = training.budget.episodes  # the summary counts each seed's first N episodes only
        summaries = log.summary(step, training.timing)
    finally:
        log.close()
    states = [runner] if len(cfgs) == 1 else _split_lanes(jax.device_get(runner), len(cfgs))
    return [TrainResult(state, training.budget.first(variant_log.episode_arrays()), variant_log.eval_arrays(),
                        variant_log.update_arrays(), summary, variant.values)
            for state, variant_log, summary, variant in zip(states, log.logs, summaries, variants)]


def _check(cfgs: list[DictConfig], lanes: int, sweep_cfg: DictConfig | None) -> None:
    """Every check of the configs that needs no program, in the order that keeps each message true."""
    for c in cfgs:
        check_known_keys(c)  # no key that nothing reads
        check_values(c)  # every key in range, before JAX starts (the lanes size the CPU devices)
    prepare_cpu(lanes, strict=False)
    what = f"a sweep of {len(cfgs)} variants × num_seeds={cfgs[0].num_seeds}" if sweep_cfg is not None else None
    check_devices(lanes, what)  # on CPU one device per lane, or a clear refusal
    for c in cfgs:
        check_config(c)


class Training:
    """The Python side of one run (or sweep): its compiled chunk, one chunk after another, evaluation and saving."""

    def __init__(self, cfgs: list[DictConfig], variants: list[Variant], programs: Programs, lanes: int):
        self.cfgs, self.cfg, self.variants, self.programs, self.lanes = cfgs, cfgs[0], variants, programs, lanes
        self.mesh = seed_mesh(lanes)
        self.sharding = jax.sharding.NamedSharding(self.mesh, P("seed"))
        self.hp = jax.device_put(_lane_inputs(cfgs), self.sharding)
        self.schedule = Schedule.of(self.cfg)
        self.budget = Budget.of(self.cfg)
        self.timing = {"compile_seconds": 0.0, "train_seconds": 0.0, "train_env_steps": 0}
        self.chunk = None
        self.recorder = (videos.Recorder(programs, len(cfgs), self.cfg.num_seeds, self.compiled)
                         if videos.enabled(self.cfg) else None)

    def compiled(self, name, lower):
        """A program compiled once per process (its compile seconds counted in this run's)."""
        program, seconds = self.programs.compiled(name, lower)
        self.timing["compile_seconds"] += seconds
        return program

    def first_runner(self, key, start: StartPoint) -> Runner:
        """The lanes' state at the start: restored from the start point's checkpoints or made from the keys; and the
        chunk program compiled, both checked against the memory there is before the run directory is claimed."""
        keys = seed_keys(seed_key(self.cfg.seed) if key is None else key, self.cfg.num_seeds)
        if len(self.cfgs) > 1:
            keys = jnp.concatenate([keys] * len(self.cfgs))  # each variant's seeds: the keys of a run alone
        lane_shapes = jax.eval_shape(self.programs.init, keys, self.hp)
        memory.check_state(lane_shapes)  # before anything of that size is made or compiled
        if start.checkpoints:
            seed_shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct((self.cfg.num_seeds, *x.shape[1:]), x.dtype),
                                       lane_shapes)
            parts = [checkpoint.restore(path, seed_shapes) for path in start.checkpoints]
            runner = parts[0] if len(parts) == 1 else jax.tree.map(lambda *xs: np.concatenate(xs), *parts)
        else:
            runner = self.programs.init(keys, self.hp)
        runner = jax.device_put(runner, self.sharding)
        blocks = self.schedule.chunk_blocks
        self.chunk = self.compiled(("chunk", blocks),
                                   lambda: self.programs.chunk(blocks).lower(runner, self.hp, True, blocks))
        memory.check_program(self.chunk, lane_shapes, self.mesh.size)  # its buffers and temporaries
        return runner

    def next_steps(self, step: int) -> int:
        """Env steps of the chunk that starts at `step`: a full chunk, the rest of the warm-up, or the budget's rest,
        cut to end at the next multiple of `eval_every` and of `checkpoint_every` (the first block end at or past
        it), so evaluations and checkpoints happen at those steps. The chunk program takes its length as an input:
        a cut chunk is the same program, and the steps it runs are the same steps."""
        schedule, block = self.schedule, self.schedule.steps_per_block
        learn = step >= schedule.warmup_steps
        steps = schedule.chunk_steps if learn else min(schedule.chunk_steps, schedule.warmup_steps - step)
        if not self.budget.episodes:
            steps = min(steps, math.ceil((self.cfg.total_steps - step) / block) * block)
        for every in (self.cfg.eval_every, self.cfg.checkpoint_every):
            if every:
                steps = min(steps, math.ceil(((step // every + 1) * every - step) / block) * block)
        return steps

    def run_chunk(self, runner, learn: bool, num_blocks: int):
        """One compiled chunk: the new state, and its episodes, metrics and finiteness without the padding rows."""
        begin = time.perf_counter()
        runner, episodes, metrics, finite = jax.block_until_ready(self.chunk(runner, self.hp, learn, num_blocks))
        steps = num_blocks * self.schedule.steps_per_block
        self.timing["train_seconds"] += time.perf_counter() - begin
        self.timing["train_env_steps"] += steps * self.lanes
        episodes = jax.tree.map(lambda x: x[:, :steps], episodes)  # the rows after num_blocks are the program's padding
        return runner, episodes, jax.tree.map(lambda x: x[:, :num_blocks], metrics), finite[:, :num_blocks]

    def evaluate(self, runner, step: int):
        evaluate = self.compiled(("evaluate",),
                                 lambda: self.programs.evaluate.lower(runner.agent, runner.eval_key, step, self.hp))
        return jax.device_get(evaluate(runner.agent, runner.eval_key, step, self.hp))

    def loop(self, runner, start: StartPoint, log: SweepLog, run_dir, progress: bool):
        """Chunks until the budget is spent: log each, evaluate and checkpoint when due, stop cleanly on a signal.
        Returns the final state and env step."""
        cfg, schedule, budget = self.cfg, self.schedule, self.budget
        run_dirs = [variant_log.dir for variant_log in log.logs]
        step, last_good = start.step, start.checkpoints or None
        counts = _episode_counts(start.histories, cfg.num_seeds)  # episodes finished per lane
        log.start(step, None if budget.episodes else cfg.total_steps, progress)
        with stop_signals(enabled=run_dir is not None) as stops:
            while not budget.finished(step, counts):
                learn, steps = step >= schedule.warmup_steps, self.next_steps(step)
                new_runner, episodes, metrics, finite = self.run_chunk(runner, learn, steps // schedule.steps_per_block)
                _stop_if_diverged(step, schedule, metrics, finite, last_good, self.variants)
                runner, start_step, step = new_runner, step, step + steps
                episodes = jax.device_get(episodes)
                counts = counts + np.asarray(episodes[0]).sum(axis=1)
                log.episodes(start_step, episodes)
                if learn:
                    log.updates(step, jax.device_get(metrics))
                if cfg.eval_every and (step // cfg.eval_every > start_step // cfg.eval_every
                                       or budget.finished(step, counts)):  # and always at the end
                    log.evals(step, self.evaluate(runner, step))
                    if self.recorder is not None and run_dir is not None:  # reads the state, changes nothing
                        log.videos(step, self.recorder(runner, self.hp, step))
                # A stop signal read here is saved for; one that comes later stops after this chunk's save if it
                # came during it, else after the next chunk.
                stopping, saved = stops.pending, False
                if run_dir is not None and (budget.finished(step, counts) or stopping or (
                        cfg.checkpoint_every and step // cfg.checkpoint_every > start_step // cfg.checkpoint_every)):
                    last_good, saved = _save(run_dirs, self.cfgs, step, runner), True
                log.progress(step, self.timing)
                if (stopping or (saved and stops.pending)) and not budget.finished(step, counts):
                    stops.handle(step, last_good)  # raises Preempted, or hands the signal to its earlier handler
        return runner, step


def _lane_inputs(cfgs: list[DictConfig]) -> dict[str, np.ndarray]:
    """The hyperparameter inputs of every lane, variant-major: each variant's values once per seed."""
    per_variant = [sweep.inputs(agents.algo_config(c)) for c in cfgs]
    return {k: np.repeat(np.stack([inputs[k] for inputs in per_variant]), cfgs[0].num_seeds) for k in per_variant[0]}


def _split_lanes(tree, num_variants: int) -> list:
    """Host arrays with a leading lane axis, as one tree per variant (seed axis first)."""
    def part(i):
        return jax.tree.map(lambda x: x.reshape(num_variants, -1, *x.shape[1:])[i], tree)

    return [part(i) for i in range(num_variants)]


def _save(run_dirs: list[Path], cfgs: list[DictConfig], step: int, runner: Runner) -> list[Path]:
    """Checkpoint every variant into its own run directory (as a run alone would); returns their paths."""
    if len(run_dirs) == 1:
        return [checkpoint.save(run_dirs[0], step, runner, _meta(cfgs[0]), cfgs[0].keep_checkpoints)]
    parts = _split_lanes(jax.device_get(runner), len(run_dirs))
    return [checkpoint.save(d, step, part, _meta(c), c.keep_checkpoints) for d, c, part in zip(run_dirs, cfgs, parts)]


def _episode_counts(histories: list[dict], num_seeds: int) -> np.ndarray:
    """Episodes per lane in the runs' carried-over metrics.csv rows."""
    return np.concatenate([Budget.counts(h.get("metrics.csv", []), num_seeds) for h in histories])


@dataclasses.dataclass(frozen=True)
class Budget:
    """When a run ends: after `total_steps` env steps per seed, or, with `total_episodes=N`, once every
    seed has finished N episodes. Seeds run in lockstep, so faster seeds run on: metrics.csv records
    every episode (a resumed, longer run needs them), the summary and `TrainResult` count each seed's
    first N."""

    total_steps: int
    episodes: int | None

    @classmethod
    def of(cls, cfg: DictConfig) -> "Budget":
        return cls(cfg.total_steps, cfg.get("total_episodes"))  # ranges: possjax.validation

    @staticmethod
    def counts(rows: list[dict], num_seeds: int) -> np.ndarray:
        """Episodes per seed in metrics.csv rows."""
        seeds = np.array([int(r["seed"]) for r in rows], int)
        return np.bincount(seeds, minlength=num_seeds)[:num_seeds]

    def reached(self, counts: np.ndarray) -> bool:
        return bool(np.all(counts >= self.episodes))

    def finished(self, step: int, counts: np.ndarray) -> bool:
        return self.reached(counts) if self.episodes else step >= self.total_steps

    def first(self, episodes: dict) -> dict:
        """Episode columns restricted to each seed's first N episodes (all of them without an episode budget)."""
        if not self.episodes or "seed" not in episodes:
            return episodes
        seeds = episodes["seed"].astype(int)
        rank = np.zeros(len(seeds), int)
        for s in np.unique(seeds):
            rank[seeds == s] = np.arange((seeds == s).sum())
        return {k: v[rank < self.episodes] for k, v in episodes.items()}


class StartPoint(NamedTuple):
    """Where a run starts: env step, the checkpoints it restores (one per variant; none: a fresh start) and the
    metrics rows it carries over (one dict of file name -> rows per variant)."""

    step: int
    checkpoints: list[Path]
    histories: list[dict]


def unfinished_run(run_dir, variants: list[Variant], sweep_cfg: DictConfig | None) -> list[Path] | None:
    """The variants' directories of an unfinished run of this config in `run_dir`, which then continues in place
    (what a requeued job needs); None when `run_dir` holds no run. A finished run, or one of another config, is
    refused: it is never written into."""
    if not holds_run(run_dir):
        return None
    dirs = [Path(run_dir)] if sweep_cfg is None else [Path(run_dir) / v.name for v in variants]
    configs = [(Path(run_dir), sweep_cfg or variants[0].cfg)]  # the run's (or the sweep's), then each variant's
    configs += [(d, v.cfg) for d, v in zip(dirs, variants) if d != Path(run_dir) and (d / "config.yaml").is_file()]
    for where, requested in configs:
        changed = differing_keys(experiment(load_saved_config(where, what="run directory")), experiment(requested))
        if changed:
            shown = ", ".join(f"{k} {a!r} there, {b!r} here" for k, (a, b) in list(changed.items())[:3])
            raise ConfigError(f"Run directory {where} already holds a run of another config ({shown}); choose a new "
                              "directory (resume= reads the old one and writes a new one).")
    finished = [d / "summary.json" for d in dirs if (d / "summary.json").exists()]
    if finished:
        raise ConfigError(f"Run directory {run_dir} already holds this run, finished ({finished[0]}); to train it "
                          f"longer: resume={run_dir} total_steps=<more> (into a new directory).")
    return dirs


def _start_point(variants: list[Variant], own: list[Path] | None, sweep_cfg: DictConfig | None) -> StartPoint:
    """The run's own latest checkpoints when it continues in place, else those of `resume=`, else step 0; every
    checkpoint's recorded config checked against the config.yaml it comes with."""
    cfgs = [v.cfg for v in variants]
    cfg, origin = cfgs[0], (sweep_cfg or cfgs[0]).get("resume")
    if own is not None and all(checkpoint.completed(d) for d in own):
        sources = own
    elif origin:  # everything about the old run is checked before the new directory is claimed
        if sweep_cfg is not None:
            check_resumable(load_saved_config(origin), sweep_cfg, origin)
        for c in cfgs:
            check_resumable(load_saved_config(c.resume), c, c.resume)
        sources = [Path(c.resume) for c in cfgs]
    else:
        return StartPoint(0, [], [{} for _ in cfgs])
    step, paths = _resume_point([str(d) for d in sources])
    for c, path in zip(cfgs, paths):
        check_record(c, checkpoint.read_meta(path) or {}, path)
    histories = [read_history(d, upto_step=step) for d in sources]
    if sources is not own:
        budget = Budget.of(cfg)
        if not budget.episodes and step >= cfg.total_steps:
            raise ConfigError(f"resume={origin} already reached step {step}; raise total_steps to train on.")
        if budget.episodes and budget.reached(_episode_counts(histories, cfg.num_seeds)):
            raise ConfigError(f"resume={origin} already finished {budget.episodes} episodes per seed; "
                              "raise total_episodes to train on.")
    return StartPoint(step, paths, histories)


def _without_unscheduled_last_eval(start: StartPoint, cfg: DictConfig, block: int) -> list[dict]:
    """The carried-over histories without an evaluation at the start step that this run's schedule would not have
    made: a finished run evaluates its last step, and a run that trains on past it does not, so a longer run
    resumed from a shorter one keeps the uninterrupted run's eval.csv."""
    every, step = cfg.eval_every, start.step
    if not every or step // every > (step - block) // every:  # no schedule, or an evaluation was due there
        return start.histories
    return [{**h, "eval.csv": [r for r in h["eval.csv"] if r["step"] != step]} if "eval.csv" in h else h
            for h in start.histories]


def _resume_point(run_dirs: list[str]) -> tuple[int, list[Path]]:
    """The step and paths of the checkpoints a resumed run (or sweep) continues from: the newest intact one
    (for a sweep, the newest step at which every variant has one)."""
    if len(run_dirs) > 1:
        return sweep.common_checkpoint(run_dirs)
    try:
        step, path = checkpoint.latest(run_dirs[0])
        return step, [path]
    except ConfigError as err:
        origin = load_saved_config(run_dirs[0]).get("resume")
        if origin and checkpoint.completed(origin):
            raise ConfigError(f"{err} That run continued {origin}, whose checkpoints are still there: "
                              f"resume={origin} instead.") from None
        raise


def load_run(run_dir: str | Path) -> tuple[DictConfig, int, Runner, Programs]:
    """A finished or interrupted run's config, latest checkpoint step and state (host arrays, seed axis first)."""
    cfg = load_saved_config(run_dir)
    step, path = checkpoint.latest(run_dir)
    prepare_cpu(cfg.num_seeds, strict=False)
    programs = PROGRAMS.get(cfg, cfg.num_seeds)
    template = jax.eval_shape(programs.init, seed_keys(seed_key(0), cfg.num_seeds), _lane_inputs([cfg]))
    return cfg, step, checkpoint.restore(path, template), programs


def _meta(cfg: DictConfig) -> dict:
    """What a checkpoint records of its run: the config it was trained with (cross-checked on resume)."""
    return {"env": cfg.env.name, "algo": cfg.algo.name, "num_seeds": cfg.num_seeds,
            "config_sha256": experiment_digest(cfg), "config": experiment(cfg)}


def _stop_if_diverged(start_step, schedule, metrics, finite, last_good, variants):
    """Raise TrainingDiverged naming the first bad step and seed; nothing of the bad chunk is saved."""
    finite = np.asarray(jax.device_get(finite))  # [lanes, blocks]: metrics finite (and, in the last block, the agent state)
    if finite.all():
        return
    lanes, blocks = np.nonzero(~finite)
    first = np.argmin(blocks)
    lane, bad_step = int(lanes[first]), start_step + (int(blocks[first]) + 1) * schedule.steps_per_block
    loss = np.asarray(jax.device_get(metrics["loss"]))[lane, blocks[first]]
    variant, seed = divmod(lane, variants[0].cfg.num_seeds)
    where = f"seed {seed}" + (f" of variant {variants[variant].name}" if variants[variant].name else "")
    kept = ("no checkpoint had been written yet" if not last_good else f"the last good checkpoint is {last_good[0]}"
            if len(last_good) == 1 else f"the last good checkpoints are {', '.join(map(str, last_good))}")
    raise TrainingDiverged(f"Training diverged: NaN/inf in the loss or parameters at env step {bad_step} of {where} "
                           f"(loss {loss}). The run stopped without saving the bad state; {kept}.")
