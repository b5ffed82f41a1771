"""Command line: `python -m experiments.run env=cartpole algo=dqn [key=value ...]` in the checkout;
installed, `possjax-run ...` or `python -m possjax.experiments.run ...` from any folder.

Hydra builds the config from experiments/conf/config.yaml (possjax's run defaults, possjax/conf/, with the
thesis's presets) and the overrides; the run writes
into Hydra's run directory (outputs/<env>-<algo>/<time>/). `resume=RUN_DIR`
continues an earlier run from its latest checkpoint into a new directory.
`sweep.algo.KEY=[v1,v2,...]` trains those values as one compiled program, one run
directory per variant inside Hydra's (`possjax.sweep`). `--multirun` runs a sweep,
one job per run, through Hydra's basic launcher or
`hydra/launcher=joblib|submitit_local|submitit_slurm` (possjax.experiments.launchers).
"""

from __future__ import annotations

import os
import signal
import sys


def _stopped_while_importing(signum, _frame) -> None:
    print(f"stopped by {signal.Signals(signum).name} before training began, with nothing to save; "
          f"{_AGAIN}", file=sys.stderr, flush=True)
    os._exit(75)  # possjax.preemption.PREEMPTED_EXIT_CODE (not importable yet), as its StopGuard exits


# A cluster may stop a job while it imports (seconds): the stop signals are held from the first line on, by this
# stand-in until `main` hands them to possjax.preemption (with the handlers that were there before it).
_AGAIN = "the same command (as a requeued job is) starts the run again."
_BEFORE_US: dict = {}
if __name__ == "__main__" or os.path.basename(sys.argv[0]) == "possjax-run":
    # installed, possjax's first lines held them while it imported: the handlers before are in its record
    _HELD = getattr(sys.modules.get("possjax"), "_STOP_SIGNALS_HELD", {})
    for _sig in (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2):
        if signal.getsignal(_sig) is not signal.SIG_IGN:
            _previous = signal.signal(_sig, _stopped_while_importing)
            _BEFORE_US[_sig] = _HELD.get(_sig, _previous)

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from hydra.experimental.callback import Callback  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from possjax import preemption  # noqa: E402
from possjax.experiments import launchers  # noqa: E402

launchers.register()  # before Hydra composes: possjax's launcher defaults (experiments/launcher_defaults/)


class OutputDirCheck(Callback):
    """Refuse, in one line, an output folder that cannot be created, before Hydra tries (and prints a traceback)."""

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        self._check(config.hydra.run.dir)

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        self._check(config.hydra.sweep.dir)

    @staticmethod
    def _check(path: str) -> None:
        existing = os.path.abspath(path)
        while not os.path.exists(existing):
            existing = os.path.dirname(existing)
        if not os.path.isdir(existing):
            where = "is" if existing == os.path.abspath(path) else f"is below {existing}, which is"
            _exit(2, f"error: cannot make the run directory {path}: it {where} a file, not a folder.")
        if not os.access(existing, os.W_OK):
            _exit(2, f"error: cannot write the run directory {path}: {existing} is not writable (or read-only).")


INFO_FLAGS = {"-h", "--help", "--hydra-help", "--version", "-sc", "--shell-completion", "--info", "-i"}


def main() -> None:
    """The CLI: a bad command line (an unknown group choice or key, a launcher whose plugin is not installed,
    anything Hydra cannot compose) is refused in one line with exit code 2; `sweep.algo.KEY=[...]` becomes
    `++sweep.algo.KEY=[...]` (config.yaml's `sweep` node is empty, and Hydra adds a key there only with `++`),
    and `env=gymnax/<id>` becomes `env=gymnax env.name=gymnax/<id>` (so do brax/<name> and package.module:function:
    Hydra's env group needs a file per choice, `possjax.config.expand_env_choice`); then Hydra runs `run`."""
    from possjax.config import expand_env_choice
    from possjax.sweep import hydra_override

    with stops_outside_the_loop():
        problem = launchers.missing_plugin(sys.argv[1:]) or command_line_problem(sys.argv[1:])
        if problem:
            _exit(2, f"error: {problem}")
        sys.argv = [sys.argv[0], *map(hydra_override, expand_env_choice(sys.argv[1:]))]
        run()


def stops_outside_the_loop():
    """The command's stop signals outside the training loop (`possjax.preemption.StopGuard`): one line, then exit
    75 (a guard already installed, `main`'s, is kept)."""
    # the stand-in's record only where it stands in (a job's process has its own handlers, submitit's)
    before = {sig: handler for sig, handler in _BEFORE_US.items() if signal.getsignal(sig) is _stopped_while_importing}
    return preemption.guarded(preemption.PREEMPTED_EXIT_CODE, advice=f"; {_AGAIN}", originals=before)


def command_line_problem(argv: list[str]) -> str | None:
    """What Hydra would refuse in `argv`'s overrides, as one line (None: they compose). Each value of a
    `--multirun` sweep of a group is checked, and the config of the sweeps' first values is composed."""
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from omegaconf import OmegaConf

    from possjax import ConfigError
    from possjax.config import check_known_keys, compose_config, expand_env_choice, group_choices, groups
    from possjax.validation import check_values

    if INFO_FLAGS & set(argv):
        return None
    try:
        arguments = get_args_parser().parse_args(argv)
        overrides = OverridesParser.create().parse_overrides(expand_env_choice(arguments.overrides))
    except ConfigError as err:
        return str(err)
    except SystemExit:
        return None  # argparse has printed its usage line and exits itself below, in Hydra
    except Exception as err:  # noqa: BLE001 - Hydra's override grammar: a parse error
        return _one_line(err)
    if not arguments.multirun:
        several = next((o for o in overrides if o.is_sweep_override()), None)
        if several is not None:
            return _not_a_multirun(several, arguments.overrides)
    first = []
    for override in overrides:
        values = list(override.sweep_string_iterator()) if override.is_sweep_override() else [
            override.get_value_element_as_str()]
        group = override.key_or_group
        if group == "hydra/launcher" and not {*values} <= {"basic", *launchers.PLUGINS}:
            return f"hydra/launcher={values[0]} is not a launcher; choose one of basic, {', '.join(launchers.PLUGINS)}."
        if group.startswith(("hydra.", "hydra/")):
            continue  # Hydra's own settings: not part of the run's config
        if group in groups() and not override.is_delete():
            options = group_choices(group)
            unknown = [v for v in values if v not in options]
            if unknown:
                return f"{group}={unknown[0]} is not {'an' if groups()[group][0] in 'aeiou' else 'a'} {groups()[group]}; " \
                       f"choose one of {', '.join(options)}."
        first.append(f"{override.get_key_element()}={values[0]}" if not override.is_delete() or values[0] != "null"
                     else override.get_key_element())
    try:
        cfg = compose_config(first)
        check_known_keys(cfg)
        check_values(cfg)
    except ConfigError as err:
        return str(err)
    except Exception as err:  # noqa: BLE001 - whatever Hydra or OmegaConf refuses
        unknown = _unknown_key(err)
        if unknown is not None:  # say so as for `+KEY=` (and not Hydra's advice to add it with `+`)
            try:
                cfg = compose_config([o for o in first if o.split("=", 1)[0] != unknown])
                OmegaConf.set_struct(cfg, False)
                OmegaConf.update(cfg, unknown, 0, force_add=True)
                check_known_keys(cfg)
            except ConfigError as refusal:
                return str(refusal)
            except Exception:  # noqa: BLE001 - fall back to Hydra's own words
                pass
        return _one_line(err)
    return None


def _not_a_multirun(override, typed: list[str]) -> str:
    """A list of values (`KEY=a,b`, `range(...)`) without --multirun, which Hydra refuses as "ambiguous": what to
    type instead, for a sweep in one program (`algo.*` keys) and for separate runs."""
    key = override.key_or_group
    shown = next((t for t in typed if t.lstrip("+~").split("=", 1)[0] == key), override.input_line or key)
    value = shown.split("=", 1)[1] if "=" in shown else ",".join(override.sweep_string_iterator())
    listed = value if "(" not in value else ",".join(override.sweep_string_iterator())
    swept = key[len("sweep."):] if key.startswith("sweep.algo.") else key if key.startswith("algo.") else None
    sweep = f"for a sweep in one compiled program, sweep.{swept}=[{listed}]; " if swept else ""
    runs = f"{swept}={value}" if key.startswith("sweep.") else shown
    return f"{shown} lists several values, but a run takes one: {sweep}for separate runs, --multirun {runs}."


def _unknown_key(err: Exception) -> str | None:
    """The key of Hydra's "Could not override 'KEY'" (a key no config file has), else None."""
    cause = err.__cause__ or err.__context__
    return getattr(cause, "full_key", None) if cause is not None and "not in struct" in str(cause) else None


def _one_line(err: Exception) -> str:
    """Hydra's message, which spans several lines, as one (without its list of search paths)."""
    text = str(err).split("Config search path")[0]
    return " ".join(line.strip() for line in text.splitlines() if line.strip())


@hydra.main(config_path="conf", config_name="config", version_base=None)
def run(cfg: DictConfig) -> None:
    """One run or one vmapped sweep (a Hydra job): train the composed config into Hydra's output directory."""
    import warnings

    from possjax.experiments import cli

    cli.quiet_libraries()
    warnings.formatwarning = lambda message, *_: f"warning: {message}\n"

    from possjax import ConfigError, Preempted, TrainingDiverged
    from possjax.preemption import PREEMPTED_EXIT_CODE

    cli.use_compile_cache(cfg.get("compile_cache"))
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        with stops_outside_the_loop() as guard:  # a job's process of --multirun has no `main`
            if guard is not None:  # Hydra made the directory: a stop before the run claims it leaves nothing
                guard.cleanups.append(lambda: _remove_if_empty(run_dir))
            results = _train(cfg, run_dir)
    except (ConfigError, TrainingDiverged) as err:
        _remove_if_empty(run_dir)  # Hydra made it; a refused run leaves nothing behind
        _exit(2, f"error: {err}")
    except Preempted as err:
        if not err.checkpoints:  # `train`'s own guard (outside the loop)
            _exit(PREEMPTED_EXIT_CODE, f"{err}; {_AGAIN}")
        where = err.checkpoints[0] if len(err.checkpoints) == 1 else f"the checkpoints of step {err.step}"
        _exit(PREEMPTED_EXIT_CODE, f"stopped by {err.signal_name} at env step {err.step}, after writing {where}. "
              f"Started again into {run_dir} with the same config (as a requeued job is), the run continues from "
              f"there; or continue it with: python -m experiments.run resume={run_dir}")
    except KeyboardInterrupt:
        _exit(130, f"interrupted. {_what_survived(cfg, run_dir)}")
    except OSError as err:
        _remove_if_empty(run_dir)
        what = err.strerror or str(err)
        what += f": {err.filename}" if err.filename and str(err.filename) not in what else ""
        _exit(1, f"error: the run could not write its files ({what}). {_what_survived(cfg, run_dir)}")
    for result in results:
        s, variant = result.summary, " ".join(f"{k}={v}" for k, v in result.variant.items())
        returns = ", ".join(f"{r:.1f}" for r in s["mean_return_last_20_episodes"])
        print(f"{s['env']}/{s['algo']}{' ' + variant if variant else ''}: mean return of the last 20 episodes per "
              f"seed: {returns}; {s['env_steps_per_second']:,.0f} env-steps/s after {s['compile_seconds']:.1f} s of "
              f"compile. Run directory: {run_dir}")


def _train(cfg: DictConfig, run_dir: str) -> list:
    from possjax import compose_config, train, train_sweep

    if cfg.resume:  # the saved run's config, num_seeds included, before JAX sizes its devices
        cfg = compose_config(list(HydraConfig.get().overrides.task))
    # key None: PRNGKey(cfg.seed), made after the devices are set up
    return train_sweep(None, cfg, run_dir=run_dir) if cfg.get("sweep") else [train(None, cfg, run_dir=run_dir)]


def _what_survived(cfg: DictConfig, run_dir: str) -> str:
    """Which checkpoint a stopped run can be resumed from, as a sentence."""
    import warnings

    from possjax import checkpoint, sweep

    for source in (run_dir, cfg.get("resume")):
        if source and os.path.isdir(source):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    if sweep.is_sweep_dir(source):
                        step, _ = sweep.common_checkpoint([e.path for e in os.scandir(source) if e.is_dir()])
                        return (f"Every variant of the sweep has an intact checkpoint at step {step}; continue "
                                f"with: python -m experiments.run resume={source}")
                    step, path = checkpoint.latest(source)
                except Exception:  # noqa: BLE001 - none intact there
                    continue
            return (f"The latest intact checkpoint is {path} (step {step}); continue with: "
                    f"python -m experiments.run resume={source}")
    return "No checkpoint had been written yet."


def _remove_if_empty(path: str) -> None:
    """Remove the run directory, and its parents inside the working directory, while they are empty."""
    here, path = os.path.abspath(os.getcwd()), os.path.abspath(path)
    while True:
        try:
            os.rmdir(path)
        except OSError:
            return  # not empty (it holds another run) or already gone
        path = os.path.dirname(path)
        if not path.startswith(here + os.sep):
            return


def _exit(code: int, message: str) -> None:
    print(message, file=sys.stderr)
    sys.exit(code)


if __name__ == "__main__":
    main()
