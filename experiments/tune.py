"""Hyperparameter tuning: `python -m experiments.tune name=NAME space.algo.KEY=SPEC ... [run overrides ...]`.

An Optuna study whose trials train as the lanes of one compiled program: each batch of
`lanes` trials that the sampler proposes (Optuna's ask) is one vmapped sweep of their
configs (`possjax.sweep`), and their scores are told back once it has trained.

    python -m experiments.tune name=cartpole_dqn trials=64 lanes=8 \\
        space.algo.lr=log:1e-4:3e-3 space.algo.tau=0.001:0.1 space.algo.gamma=0.95:0.999 \\
        env=cartpole algo=dqn num_seeds=2 total_steps=20000

The tuner's keys (everything else is a run override, as for `experiments.run`):

- `name=` the study's name (required); `out=` its folder's parent (default `tune`): the study writes
  `<out>/<name>/`, which holds its database, one sweep directory per batch, the plots and `best.yaml`.
- `trials=` how many trials the study has when it is done (default 64); raising it later and giving
  the same command again continues the study to the new number.
- `lanes=` trials per compiled program, i.e. per batch (default 8): a batch trains `lanes × num_seeds`
  lanes, on CPU one XLA device each.
- `space.algo.KEY=SPEC` the search space: `LOW:HIGH` (uniform), `log:LOW:HIGH` (log-uniform; integers for
  an integer key) or `[a,b,...]` (a choice). Only the algo's numeric hyperparameters that the compiled
  program takes as inputs (`[sweepable]`, `possjax.sweep`) go into lanes. A key that shapes the program
  (`hidden`, `size`, `batch_size`, schedules, switches) may be searched as a choice only: the trials of
  a batch are then grouped by their values of such keys, one program (one sweep) per group. A range of
  such a key is refused, since every trial would compile its own program.
- `objective=METRIC:WINDOW` what a trial scores (default `eval:0.1`): `eval` is the mean greedy evaluation
  return (eval.csv) at the evaluations in the last WINDOW fraction of `total_steps`, `train` the mean return
  of the training episodes (metrics.csv) that end there, with `total_episodes` the last WINDOW fraction of
  each seed's episodes; each seed's mean, then their mean over the run's seeds (`seed`, `num_seeds`: the
  tuning seeds). The study maximises it.
- `storage=` the study's database, any URL of Optuna's RDB storage (default
  `sqlite:///<out>/<name>/study.db`); `sampler_seed=` (default 0): Optuna's TPE sampler, seeded per trial.
- `tuned_dir=` where the best config is written as `<name>.yaml`, an override file used as
  `+tuned=<name>` (default: experiments/conf/tuned/); `compile_cache=` as for
  `experiments.run`; `progress=false` turns the bar over trials off.

Nothing is lost when the tuner stops. Batches are told in full before the next is asked, so the trials
that are RUNNING in the database are those of the last batch; the same command started again (after
kill -9, SIGTERM or a preemption) first continues that batch: its sweep continues in its directory from
its lanes' latest checkpoints, bit for bit as runs do, and the trials not yet told are scored from their
run directories' files and told. No trial is asked again or told twice, and every score is computed from
the files (never from memory), so a study that was stopped and continued has the same trials and scores
as one that was not. The sampler is seeded by the trial's number, so each ask depends on the database
alone. One tuner process at a time works on a study (a lock in its folder). A trial whose lane diverges
(NaN) is told FAIL with the reason, and the rest of its program is trained again without it.

At the end the tuner writes `<out>/<name>/best.yaml` and `<tuned_dir>/<name>.yaml` (the best trial's
values as an override file), `importance.png` (Optuna's PED-ANOVA importances) and `history.png`
(optimization history), both with Optuna's matplotlib backend, and `trials.csv`.
There is no pruner: the lanes of a program run to its end together.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
from dataclasses import dataclass, replace
from pathlib import Path

USAGE = ("usage: python -m experiments.tune name=NAME space.algo.KEY=SPEC [...] [trials=64] [lanes=8] "
         "[objective=eval:0.1] [storage=URL] [out=tune] [sampler_seed=0] [tuned_dir=DIR] [compile_cache=DIR|null] "
         "[progress=true] [run overrides ...]")
TUNER_KEYS = ("name", "trials", "lanes", "objective", "storage", "out", "sampler_seed", "tuned_dir", "compile_cache",
              "progress")
METRICS = {"eval": "mean greedy evaluation return", "train": "mean training-episode return"}
RECORD = "possjax"  # the study's user attribute that holds what it tunes (a later command must ask the same)
INTERRUPTED = "interrupted"  # a trial's user attribute: its process stopped while its values were drawn
FAILED = "failed"  # a trial's user attribute: why it failed
DIVERGED = "diverged"  # a trial's user attribute: its lane diverged (its program trains again without it)
RUN_DIR = "run_dir"  # a trial's user attribute: its run directory, relative to the study's folder


class TuneError(ValueError):
    """A command line or study the tuner refuses, with the reason."""


# --- the command line ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    """One key of the search space."""

    key: str  # "algo.lr"
    kind: str  # "float", "int" or "choice"
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()
    traced: bool = True  # a program input (a lane's value); else it groups the trials, one program per value

    @property
    def name(self) -> str:
        return self.key.removeprefix("algo.")

    def distribution(self):
        import optuna

        if self.kind == "choice":
            return optuna.distributions.CategoricalDistribution(self.choices)
        if self.kind == "int":
            return optuna.distributions.IntDistribution(int(self.low), int(self.high), log=self.log)
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def record(self) -> dict:
        return {"key": self.key, "kind": self.kind, "low": self.low, "high": self.high, "log": self.log,
                "choices": list(self.choices)}


@dataclass(frozen=True)
class Objective:
    metric: str  # "eval" or "train"
    window: float  # the last fraction of the budget

    def describe(self, cfg) -> str:
        budget = (f"{cfg.total_episodes} episodes of each seed" if cfg.get("total_episodes")
                  else f"{cfg.total_steps} env steps")
        return (f"{METRICS[self.metric]} over the last {self.window:g} of {budget}, averaged over the "
                f"{cfg.num_seeds} tuning seeds of seed={cfg.seed}")


DEFAULT_OBJECTIVE = Objective("eval", 0.1)  # objective=eval:0.1 (a window left out: its 0.1)


@dataclass
class Options:
    name: str
    space: list[Param]
    overrides: list[str]
    trials: int = 64
    lanes: int = 8
    objective: Objective = DEFAULT_OBJECTIVE
    storage: str | None = None
    out: str = "tune"
    sampler_seed: int = 0
    tuned_dir: str | None = None
    compile_cache: str | None = "~/.cache/possjax/xla"
    progress: bool = True

    @property
    def folder(self) -> Path:
        return Path(self.out) / self.name

    @property
    def storage_url(self) -> str:
        return self.storage or f"sqlite:///{self.folder / 'study.db'}"


def parse(argv: list[str]) -> Options:
    """The command line as Options; the search space is checked against the algo in `check_space`."""
    given, space, overrides = {}, {}, []
    for arg in argv:
        if "=" not in arg or arg.startswith("-"):
            raise TuneError(f"{arg!r} is not KEY=VALUE. {USAGE}")
        key, value = arg.split("=", 1)
        if key.startswith("space."):
            space[key.removeprefix("space.")] = value
        elif key in TUNER_KEYS:
            given[key] = value
        else:
            overrides.append(arg)
    if not given.get("name"):
        raise TuneError(f"name= is required: the study's name (its folder and database entry). {USAGE}")
    if not space:
        raise TuneError("the search space is empty: give at least one space.algo.KEY=SPEC, e.g. "
                        "space.algo.lr=log:1e-4:1e-2.")
    if any(o.split("=", 1)[0].lstrip("+~").startswith(("sweep.", "resume")) for o in overrides):
        raise TuneError("sweep.* and resume= are the tuner's to set: each batch of trials is a sweep, and the same "
                        "command continues a stopped study.")
    name = given["name"]
    if not all(c.isalnum() or c in "_-." for c in name) or name.startswith("."):
        raise TuneError(f"name={name}: letters, digits, '_', '-' and '.' only (it names a folder and a yaml file).")
    options = Options(name, [_param(k, v) for k, v in space.items()], overrides)
    for key in ("trials", "lanes", "sampler_seed"):
        if key in given:
            setattr(options, key, _integer(key, given[key], minimum=0 if key == "sampler_seed" else 1))
    if "objective" in given:
        options.objective = _objective(given["objective"])
    for key in ("storage", "out", "tuned_dir"):
        if key in given:
            setattr(options, key, given[key])
    if "compile_cache" in given:
        options.compile_cache = None if given["compile_cache"] in ("", "null", "None") else given["compile_cache"]
    if "progress" in given:
        if given["progress"].lower() not in ("true", "false"):
            raise TuneError(f"progress={given['progress']}: true or false.")
        options.progress = given["progress"].lower() == "true"
    return options


def _integer(key: str, value: str, minimum: int) -> int:
    try:
        number = int(value)
    except ValueError:
        raise TuneError(f"{key}={value}: a whole number.") from None
    if number < minimum:
        raise TuneError(f"{key}={value}: at least {minimum}.")
    return number


def _objective(text: str) -> Objective:
    metric, _, window = text.partition(":")
    if metric not in METRICS:
        raise TuneError(f"objective={text}: the metric is one of {', '.join(METRICS)} ({'; '.join(f'{k}: {v}' for k, v in METRICS.items())}), "
                        "e.g. objective=eval:0.1.")
    try:
        fraction = float(window) if window else DEFAULT_OBJECTIVE.window
    except ValueError:
        raise TuneError(f"objective={text}: the window is a fraction of the budget in (0, 1], e.g. eval:0.1.") from None
    if not 0 < fraction <= 1:
        raise TuneError(f"objective={text}: the window is a fraction of the budget in (0, 1], e.g. eval:0.1.")
    return Objective(metric, fraction)


def _param(key: str, spec: str) -> Param:
    where = f"space.{key}={spec}"
    if spec.startswith("[") and spec.endswith("]"):
        import yaml

        try:
            choices = yaml.safe_load(spec)
        except yaml.YAMLError:
            raise TuneError(f"{where}: a choice is a list of values, e.g. [64,128].") from None
        if not choices or not isinstance(choices, list) or any(isinstance(c, (list, dict)) for c in choices):
            raise TuneError(f"{where}: a choice is a non-empty list of plain values, e.g. [64,128].")
        if len({repr(c) for c in choices}) < len(choices):
            raise TuneError(f"{where} repeats a value.")
        return Param(key, "choice", choices=tuple(choices))
    parts = spec.split(":")
    log = parts[0] == "log"
    if log:
        parts = parts[1:]
    if len(parts) != 2:
        raise TuneError(f"{where}: a range is LOW:HIGH or log:LOW:HIGH (e.g. space.{key}=log:1e-4:1e-2), a "
                        "choice [a,b,...].")
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise TuneError(f"{where}: LOW and HIGH must be numbers.") from None
    if not low < high or not all(math.isfinite(v) for v in (low, high)):
        raise TuneError(f"{where}: LOW must be below HIGH (both finite).")
    if log and low <= 0:
        raise TuneError(f"{where}: a log range needs LOW > 0.")
    return Param(key, "float", low, high, log)


def check_space(options: Options, cfg) -> list[Param]:
    """Each key of the space checked against the composed config: the algo has it; a program input (traced)
    may be a range or a choice; a key that shapes the program only a choice; each range's ends and each choice
    in range (`possjax.validation`); and one that the config's code path never reads is refused (`possjax.sweep`).
    Returns the space with each key's kind settled (an integer input's range is an integer range)."""
    import copy

    from omegaconf import OmegaConf

    from possjax import ConfigError, sweep
    from possjax.validation import check_values

    algo = cfg.algo.name
    keys = sweep.traced(algo)
    out = []
    for param in options.space:
        where = f"space.{param.key}"
        if not param.key.startswith("algo.") or param.key.count(".") != 1:
            raise TuneError(f"{where}: only the algo's hyperparameters are searched (space.algo.KEY); the run's keys "
                            "(env, budget, seeds) are the study's, given as ordinary overrides.")
        if param.name not in cfg.algo or param.name == "name":
            raise TuneError(f"{where}: algo={algo} has no key {param.name!r} (its keys: "
                            f"{', '.join(k for k in cfg.algo if k != 'name')}).")
        traced = param.name in keys
        if not traced and param.kind != "choice":
            raise TuneError(f"{where}: {param.name} shapes the compiled program or picks its code path, so every "
                            f"value of a range would compile a program of its own; give a few values as a choice "
                            f"(e.g. {where}=[64,128]): the trials of a batch are then grouped by their values, one "
                            "program per group.")
        if traced and param.kind == "choice" and any(c is None for c in param.choices):
            traced = False  # null switches the key's code path off: a group of its own
        if traced and param.kind != "choice" and keys[param.name] == "int32":
            if param.low != int(param.low) or param.high != int(param.high):
                raise TuneError(f"{where}: {param.name} is an integer: give whole-number ends.")
            param = replace(param, kind="int", low=int(param.low), high=int(param.high))
        param = replace(param, traced=traced)
        values = param.choices if param.kind == "choice" else (param.low, param.high)
        for value in values:
            probe = copy.deepcopy(cfg)
            probe.algo[param.name] = value
            try:
                check_values(probe)
            except ConfigError as err:
                raise TuneError(f"{where}: {value!r} is out of range: {err}") from None
        if traced:
            point = {**OmegaConf.to_container(cfg.algo, resolve=True), param.name: values[0]}
            try:
                sweep.check_read(cfg, param.key, point)
            except ConfigError as err:
                raise TuneError(f"{where}: {str(err).removeprefix(f'sweep.{param.key}: ')}") from None
        out.append(param)
    return out


# --- the study -----------------------------------------------------------------------------------------------


def open_study(options: Options, record: dict):
    """The study in its database (created on the first command), its record checked against this command's."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        storage = optuna.storages.RDBStorage(options.storage_url)
    except Exception as err:  # noqa: BLE001 - SQLAlchemy's and Optuna's many ways to refuse a URL
        raise TuneError(f"storage={options.storage_url}: not a database Optuna can open ({_one_line(err)}); give an "
                        "SQLAlchemy URL, e.g. sqlite:///tune.db or postgresql://user@host/db.") from None
    study = optuna.create_study(study_name=options.name, storage=storage, direction="maximize", load_if_exists=True)
    if study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise TuneError(f"study {options.name} in {options.storage_url} minimises: it is not one of this tuner's.")
    saved = study.user_attrs.get(RECORD)
    if saved is None:
        if study.get_trials(deepcopy=False):
            raise TuneError(f"study {options.name} in {options.storage_url} has trials but was not made by this tuner; "
                            "choose another name=.")
        study.set_user_attr(RECORD, record)
    elif saved != record:
        changed = [k for k in sorted(set(saved) | set(record)) if saved.get(k) != record.get(k)]
        shown = "; ".join(f"{k}: {_short(saved.get(k))} there, {_short(record.get(k))} here" for k in changed[:3])
        raise TuneError(f"study {options.name} in {options.storage_url} tunes something else ({shown}); give its own "
                        "command again to continue it (trials= may be raised), or choose another name=.")
    return study


def _short(value) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= 120 else text[:117] + "..."


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())[:300]


def study_record(options: Options, space: list[Param], cfg) -> dict:
    """What the study tunes: a later command on the same study must give the same (its trials= may differ)."""
    from omegaconf import OmegaConf

    run = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items() if k not in ("compile_cache", "sweep")}
    return {"run": run, "space": [p.record() for p in space], "objective": [options.objective.metric,
                                                                           options.objective.window],
            "lanes": options.lanes, "sampler_seed": options.sampler_seed}


def counted(trials) -> list:
    """The trials that count towards trials=: all but those whose process stopped while their values were drawn."""
    return [t for t in trials if not t.user_attrs.get(INTERRUPTED)]


def ask(study, space: list[Param], seed: int):
    """A new trial, its values drawn by a TPE sampler seeded by its number (the draw depends on the database
    alone: a continued study draws what an uninterrupted one would have). The trials not yet told count as
    lies (`constant_liar`), so a batch's trials spread out."""
    import optuna

    import numpy as np

    number = len(study.get_trials(deepcopy=False))
    # a seed of its own per trial (seed + number would draw alike: nearby integers seed alike streams)
    own = int(np.random.SeedSequence([seed, number]).generate_state(1)[0])
    study.sampler = optuna.samplers.TPESampler(seed=own, constant_liar=True)
    trial = study.ask({p.key: p.distribution() for p in space})
    return trial.number


def next_batch(study, options: Options, space: list[Param]) -> list | None:
    """The trials of the batch to train now (some may be told already: a batch stopped half told), asking the
    new ones it needs; None when the study is done."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    for trial in trials:  # a process stopped inside ask: its values were not all drawn
        if trial.state == TrialState.RUNNING and set(trial.params) != {p.key for p in space}:
            study._storage.set_trial_user_attr(trial._trial_id, INTERRUPTED, True)
            study._storage.set_trial_user_attr(trial._trial_id, FAILED, "its process stopped while its values were "
                                               "drawn; asked again")
            study.tell(trial.number, state=TrialState.FAIL)
    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state == TrialState.RUNNING]
    if running:  # the last batch, stopped: those it holds, and the rest of its numbers
        first = min(t.number for t in running) // options.lanes * options.lanes
    else:
        if len(counted(trials)) >= options.trials:
            return None
        first = len(trials)
    while True:
        trials = study.get_trials(deepcopy=False)
        members = [t for t in trials if first <= t.number < first + options.lanes]
        if len(trials) >= first + options.lanes or len(counted(trials)) >= options.trials:
            return members
        ask(study, space, options.sampler_seed)


# --- training a batch --------------------------------------------------------------------------------------------


def trial_config(cfg, space: list[Param], params: dict):
    import copy

    from omegaconf import OmegaConf

    out = copy.deepcopy(cfg)
    for param in space:
        value = params[param.key]
        OmegaConf.update(out, param.key, int(value) if param.kind == "int" else value)
    return out


def trial_name(number: int) -> str:
    return f"trial-{number:04d}"


def groups(members: list, space: list[Param]) -> dict[str, list]:
    """The batch's trials by their values of the keys that shape the program: {its sweep folder's suffix: trials}."""
    static = [p for p in space if not p.traced]
    out: dict[str, list] = {}
    for trial in members:
        suffix = ",".join(f"{p.name}={trial.params[p.key]}" for p in static)
        out.setdefault(suffix, []).append(trial)
    return out


def train_group(folder: Path, trials: list, cfg, space: list[Param]) -> None:
    """The group's trials as the lanes of one compiled program, in the sweep directory `folder` (continued in
    place from its lanes' checkpoints when it holds this sweep unfinished)."""
    import possjax

    base = trial_config(cfg, [p for p in space if not p.traced], trials[0].params)  # the group's static values
    base.sweep = {}
    traced = [p for p in space if p.traced]
    points = {trial_name(t.number): {p.key: int(t.params[p.key]) if p.kind == "int" else t.params[p.key]
                                     for p in traced} for t in trials}
    possjax.train_sweep(None, base, folder, progress=False, points=points)


def finished(folder: Path, trials: list) -> bool:
    return all((folder / trial_name(t.number) / "summary.json").is_file() for t in trials)


def diverged_trial(message: str, trials: list):
    """The trial that TrainingDiverged's message names (its variant), or None."""
    for trial in trials:
        if f"variant {trial_name(trial.number)} " in message or message.endswith(f"variant {trial_name(trial.number)}"):
            return trial
    return None


def score(run_dir: Path, cfg, objective: Objective) -> float:
    """The trial's objective from its run directory's files: each seed's mean in the window, then their mean."""
    from possjax.experiments.plot import read_csv

    seeds = range(cfg.num_seeds)
    if objective.metric == "eval":
        m = read_csv(run_dir / "eval.csv")
        start = (1 - objective.window) * cfg.total_steps
        per_seed = [m["mean_return"][(m["seed"] == s) & (start <= m["step"]) & (m["step"] <= cfg.total_steps)]
                    for s in seeds]
    else:
        m = read_csv(run_dir / "metrics.csv")
        per_seed = []
        for s in seeds:
            steps, returns = m["step"][m["seed"] == s], m["episode_return"][m["seed"] == s]
            if cfg.get("total_episodes"):
                returns = returns[:cfg.total_episodes]
                keep = max(1, math.ceil(objective.window * len(returns)))
                per_seed.append(returns[len(returns) - keep:])
            else:
                start = (1 - objective.window) * cfg.total_steps
                per_seed.append(returns[(start < steps) & (steps <= cfg.total_steps)])
    empty = [s for s, values in zip(seeds, per_seed) if not len(values)]
    if empty:
        raise TuneError(f"seed {empty[0]} of {run_dir} has no {METRICS[objective.metric].removeprefix('mean ')} in the "
                        f"objective's window")
    return float(sum(sum(v) / len(v) for v in per_seed) / len(per_seed))


def run_batch(study, members: list, options: Options, cfg, space: list[Param], bar=None) -> None:
    """Train the batch's groups and tell each trial's score (a diverged lane: FAIL, its group again without it)."""
    from optuna.trial import TrialState

    from possjax import TrainingDiverged

    batch = members[0].number // options.lanes
    for suffix, group in groups(members, space).items():
        while True:
            current = {t.number: t for t in study.get_trials(deepcopy=False)}
            failed = [t.number for t in group if current[t.number].state == TrialState.FAIL and (
                current[t.number].user_attrs.get(DIVERGED) or current[t.number].user_attrs.get(INTERRUPTED))]
            active = [current[t.number] for t in group if t.number not in failed]  # their programs' lanes
            if not any(t.state == TrialState.RUNNING for t in active):
                break
            name = f"batch-{batch:04d}" + (f"-{suffix}" if suffix else "")
            name += f"-without-{'-'.join(str(n) for n in failed)}" if failed else ""
            folder = options.folder / name
            if not finished(folder, active):
                try:
                    train_group(folder, active, cfg, space)
                except TrainingDiverged as err:
                    bad = diverged_trial(str(err), active)
                    if bad is None:
                        raise
                    fail(study, bad.number, f"training diverged: {err}", bar, diverged=True)
                    continue
            for trial in active:
                if trial.state != TrialState.RUNNING:
                    continue
                run_dir = folder / trial_name(trial.number)
                study._storage.set_trial_user_attr(trial._trial_id, RUN_DIR, str(run_dir.relative_to(options.folder)))
                try:
                    value = score(run_dir, cfg, options.objective)  # the budget and seeds: the space has none
                except TuneError as err:
                    fail(study, trial.number, str(err), bar)
                    continue
                study.tell(trial.number, value)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(f"best {study.best_value:.4g} (trial {study.best_trial.number})")
            break


def fail(study, number: int, reason: str, bar=None, diverged: bool = False) -> None:
    from optuna.trial import TrialState

    trial = study.get_trials(deepcopy=False)[number]
    study._storage.set_trial_user_attr(trial._trial_id, FAILED, reason)
    if diverged:
        study._storage.set_trial_user_attr(trial._trial_id, DIVERGED, True)
    study.tell(number, state=TrialState.FAIL)
    print(f"trial {number} failed: {reason}", file=sys.stderr, flush=True)
    if bar is not None:
        bar.update(1)


# --- the results ------------------------------------------------------------------------------------------------


def write_results(study, options: Options, cfg, space: list[Param], command: str) -> dict[str, Path]:
    """best.yaml (and <tuned_dir>/<name>.yaml), trials.csv, importance.png and history.png; {what: path}."""
    from optuna.trial import TrialState

    folder, out = options.folder, {}
    trials = study.get_trials(deepcopy=False)
    out["trials"] = folder / "trials.csv"
    with open(out["trials"], "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "state", "value", *[p.key for p in space], "run_dir", "failed"])
        for t in trials:
            writer.writerow([t.number, t.state.name, "" if t.value is None else repr(t.value),
                             *[t.params.get(p.key, "") for p in space], t.user_attrs.get(RUN_DIR, ""),
                             t.user_attrs.get(FAILED, "")])
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if not complete:
        return out
    best = study.best_trial
    text = tuned_yaml(options, cfg, space, best, len(counted(trials)), command)
    out["best"] = folder / "best.yaml"
    out["best"].write_text(text, encoding="utf-8")
    tuned = Path(options.tuned_dir) if options.tuned_dir else _config_dir() / "tuned"
    tuned.mkdir(parents=True, exist_ok=True)
    out["tuned"] = tuned / f"{options.name}.yaml"
    out["tuned"].write_text(text, encoding="utf-8")
    out.update(plots(study, folder, len(complete)))
    return out


def _config_dir() -> Path:
    from possjax.experiments import conf

    return Path(conf.DIR)


def tuned_yaml(options: Options, cfg, space: list[Param], best, count: int, command: str) -> str:
    import yaml

    values = {p.name: (int(best.params[p.key]) if p.kind == "int" else best.params[p.key]) for p in space}
    lines = [
        "# @package _global_",
        f"# The best of {count} trials of the study {options.name} for env={cfg.env.name} algo={cfg.algo.name}: trial "
        f"{best.number}, score {best.value:.6g}",
        f"# ({options.objective.describe(cfg)}).",
        f"# Use: python -m experiments.run env={cfg.env.name} algo={cfg.algo.name} +tuned={options.name}",
        f"# Tuned by: {command}",
        yaml.safe_dump({"algo": values}, sort_keys=False).rstrip(),
    ]
    return "\n".join(lines) + "\n"


def plots(study, folder: Path, complete: int) -> dict[str, Path]:
    """Optuna's optimization history and parameter importances (PED-ANOVA, which needs no scikit-learn), as PNG
    with its matplotlib backend."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as optuna_plots

    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the matplotlib backend is marked experimental
        axes = optuna_plots.plot_optimization_history(study)
        out["history"] = folder / "history.png"
        axes.figure.savefig(out["history"], dpi=120, bbox_inches="tight")
        plt.close(axes.figure)
        if complete >= 2:
            try:
                axes = optuna_plots.plot_param_importances(
                    study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
            except (ValueError, RuntimeError) as err:  # e.g. every trial scored the same
                print(f"no importance plot: {_one_line(err)}", file=sys.stderr)
            else:
                out["importance"] = folder / "importance.png"
                axes.figure.savefig(out["importance"], dpi=120, bbox_inches="tight")
                plt.close(axes.figure)
    return out


# --- the command -------------------------------------------------------------------------------------------------


def tune(options: Options, command: str = "") -> dict:
    """Run (or continue) the study to `options.trials` trials; {"best": (number, value, params), "paths": ...}."""
    from possjax import ConfigError, compose_config, rundir
    from possjax.devices import prepare_cpu
    from possjax.preemption import guarded

    try:
        cfg = compose_config(options.overrides)
    except ConfigError as err:
        raise TuneError(str(err)) from None
    except Exception as err:  # noqa: BLE001 - whatever Hydra refuses
        raise TuneError(_one_line(err).split("Config search path")[0]) from None
    if options.objective.metric == "eval" and cfg.get("total_episodes"):
        raise TuneError("objective=eval needs a budget of total_steps: with total_episodes a lane's last evaluations "
                        "depend on when the slowest lane of its program finishes; use objective=train (each seed's "
                        "first total_episodes episodes).")
    if options.objective.metric == "eval" and not cfg.eval_every:
        raise TuneError("objective=eval needs evaluations: eval_every=0 makes none (or use objective=train).")
    from possjax.config import check_config, check_known_keys
    from possjax.validation import check_values

    try:  # the run's own checks, as train makes them, before any study is opened
        check_known_keys(cfg)
        check_values(cfg)
    except ConfigError as err:
        raise TuneError(str(err)) from None
    space = check_space(options, cfg)
    prepare_cpu(options.lanes * cfg.num_seeds, strict=False)  # before JAX starts: one CPU device per lane
    from possjax.devices import check_devices

    try:
        check_devices(options.lanes * cfg.num_seeds, f"lanes={options.lanes} × num_seeds={cfg.num_seeds}")
        check_config(cfg)  # the env and the algo can run together (this builds the env, so JAX has started)
    except ConfigError as err:
        raise TuneError(str(err)) from None
    if options.compile_cache:
        from possjax.experiments import cli

        cli.use_compile_cache(options.compile_cache)
    options.folder.mkdir(parents=True, exist_ok=True)
    try:
        lock = rundir.hold(options.folder / rundir.LOCK)
    except rundir.InUse as err:
        raise TuneError(f"study {options.folder} is being tuned by process {err.holder}: one tuner per study (its "
                        "lanes are the parallelism).") from None
    try:
        study = open_study(options, study_record(options, space, cfg))
        bar = None
        if options.progress:
            from tqdm import tqdm

            from optuna.trial import TrialState

            done = sum(t.state != TrialState.RUNNING for t in counted(study.get_trials(deepcopy=False)))
            bar = tqdm(total=options.trials, initial=min(done, options.trials), unit="trial", desc=options.name)
        advice = "; the study is in its database and its trials' run directories: the same command continues it"
        try:
            with guarded(75, advice=advice) as guard:
                while True:
                    if guard is not None:
                        guard.trained = False
                    members = next_batch(study, options, space)
                    if members is None:
                        break
                    run_batch(study, members, options, cfg, space, bar)
        finally:
            if bar is not None:
                bar.close()
        paths = write_results(study, options, cfg, space, command)
        complete = [t for t in study.get_trials(deepcopy=False) if t.value is not None]
        best = (study.best_trial.number, study.best_value, study.best_trial.params) if complete else None
        return {"best": best, "paths": paths, "study": study}
    finally:
        os.close(lock)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if {"-h", "--help"} & set(argv):
        print(__doc__)
        return
    from possjax import Preempted
    from possjax.experiments import cli

    cli.quiet_libraries()
    command = "python -m experiments.tune " + " ".join(argv)
    try:
        result = tune(parse(argv), command)
    except TuneError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except Preempted as err:
        print(f"{err}; the same command continues the study (the batch from its lanes' checkpoints).", file=sys.stderr)
        raise SystemExit(75) from None
    if result["best"] is None:
        print("no trial completed.")
        return
    number, value, params = result["best"]
    shown = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
    print(f"best: trial {number}, score {value:.6g}: {shown}")
    for what, path in result["paths"].items():
        print(f"{what}: {path}")


if __name__ == "__main__":
    main()
