"""Pure-JAX environments behind one functional interface (see `possjax.envs.core`).

    from possjax import envs
    env, params = envs.make("cartpole")

Environments are registered by name with a factory that imports its module only
when asked for, so `make("cartpole")` never pays for MuJoCo or Box2D imports.
Options (the `env` config group's keys other than `name`) are passed to `make`:
`time_limit` works for every env, the others go to the env's factory, e.g.
`make("sparse_lunar_lander", time_limit=0, terminal_reward="awake")`.

Three more kinds of name need no registration:

- `gymnax/<id>`: any gymnax env (`envs/gymnax_env.py`), e.g. `gymnax/Acrobot-v1`;
- `brax/<name>`: any brax env (`envs/brax_env.py`), e.g. `brax/ant`, option `backend`;
- `package.module:function`: the function, called with the options, returns an `Environment`.

`register(name, factory)` adds a name of one's own (a callable or a "module:function").
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
import io
import re
import sys
import urllib.error
import warnings
from typing import Any, Callable

from possjax.envs.core import EnvSpec, Environment, ObservationNoise, TimeLimitState

__all__ = ["EnvSpec", "Environment", "ObservationNoise", "TimeLimitState", "make", "options", "register", "registrations", "names",
           "built", "kind", "family", "other_forms", "FAMILIES", "NO_TIME_LIMIT"]

# name -> "module:function" or a callable (`register`): the factory, called with the env's options, returns an Environment.
_REGISTRY: dict[str, str | Callable[..., Environment]] = {
    "cartpole": "possjax.envs.cartpole:make_cartpole",
    "stochastic_cartpole": "possjax.envs.cartpole:make_stochastic_cartpole",
    "lunar_lander": "possjax.envs.lunar_lander:make_lunar_lander",
    "sparse_lunar_lander": "possjax.envs.lunar_lander:make_sparse_lunar_lander",
    "sparse_cartpole": "possjax.envs.cartpole:make_sparse_cartpole",
    "hopper": "possjax.envs.mujoco:make_hopper",
    "sparse_hopper": "possjax.envs.mujoco:make_sparse_hopper",
    "walker2d": "possjax.envs.mujoco:make_walker2d",
    "sparse_walker2d": "possjax.envs.mujoco:make_sparse_walker2d",
    "half_cheetah": "possjax.envs.mujoco:make_half_cheetah",
    "sparse_half_cheetah": "possjax.envs.mujoco:make_sparse_half_cheetah",
    "two_state": "possjax.envs.two_state:make_two_state",
    "deep_sea": "possjax.envs.deep_sea:make_deep_sea",
    "deep_sea_stochastic": "possjax.envs.deep_sea:make_deep_sea_stochastic",
}

# "<family>/<id>": every env of another library, made by one adapter from the id (the factory takes it first).
FAMILIES: dict[str, str] = {
    "gymnax": "possjax.envs.gymnax_env:make_gymnax",
    "brax": "possjax.envs.brax_env:make_brax",
}

_REGISTRATIONS: dict[str, int] = {}  # name -> how often `register` was called with it

# time_limit=0: no time limit. Episodes then end only by termination; the step counter
# (int32) would need 68 years of 1 kHz stepping to reach this.
NO_TIME_LIMIT = 2**31 - 1


def register(name: str, factory: str | Callable[..., Environment]) -> None:
    """Register an env under `name`: a "module:function" path or a callable, either returning an `Environment`
    (called with the env's options, the `env` config's keys but `name` and `time_limit`)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"An env name must be a non-empty string, got {name!r}.")
    if not (callable(factory) or (isinstance(factory, str) and _is_function_path(factory))):
        raise ValueError(f"register({name!r}, ...): the factory must be a callable or a 'package.module:function' "
                         f"string, got {factory!r}.")
    _REGISTRY[name] = factory
    _REGISTRATIONS[name] = _REGISTRATIONS.get(name, 0) + 1


def registrations(name: str) -> int:
    """How often `name` was registered in this process (0: never): a compiled program of the env remembers the
    count it was built under, so registering a new factory under an old name is never served the old program."""
    return _REGISTRATIONS.get(name, 0)


def names() -> list[str]:
    return sorted(_REGISTRY)


def family(name: str) -> str | None:
    """The family (`FAMILIES`) of a "gymnax/<id>" or "brax/<name>" name: "gymnax" or "brax"; None for any other."""
    prefix, slash, _ = name.partition("/")
    return prefix if slash and prefix in FAMILIES else None


def _is_function_path(name: str) -> bool:
    module, colon, function = name.partition(":")
    return bool(colon and module and function.isidentifier()
                and all(part.isidentifier() for part in module.split(".")))


def kind(name: str) -> str | None:
    """How `make` finds `name`: "registered", a family ("gymnax", "brax"), "function" (package.module:function),
    or None (it cannot make it)."""
    if name in _REGISTRY:
        return "registered"
    if family(name):
        return family(name)
    return "function" if _is_function_path(name) else None


def other_forms() -> str:
    """The kinds of env name that need no registration, as a clause of an error message."""
    return ("gymnax/<id> (any gymnax env, e.g. gymnax/Acrobot-v1), brax/<name> (any brax env, e.g. brax/ant) or "
            "package.module:function (a function returning a possjax.envs.Environment)")


def _load(path: str, what: str) -> Callable[..., Environment]:
    """The function of a "package.module:function" path; ValueError saying what could not be found."""
    module, _, function = path.partition(":")
    try:
        loaded = importlib.import_module(module)
    except ImportError as err:
        raise ValueError(f"{what}: cannot import {module} ({err}); the module must be importable (installed, or "
                         "on PYTHONPATH).") from None
    if not callable(getattr(loaded, function, None)):
        raise ValueError(f"{what}: module {module} has no function {function}.")
    return getattr(loaded, function)


def _factory(name: str) -> Callable[..., Environment]:
    found = kind(name)
    if found is None:
        raise ValueError(f"Unknown env {name!r}. Registered envs: {', '.join(names())}. Or name one by "
                         f"{other_forms()}.")
    if found == "function":
        return _load(name, f"env={name}")
    if found != "registered":
        return functools.partial(_load(FAMILIES[found], f"env={name}"), name.partition("/")[2])
    factory = _REGISTRY[name]
    return factory if callable(factory) else _load(factory, f"env={name} (registered as {factory})")


def make(name: str, time_limit: int | None = None, **options) -> tuple[Environment, Any]:
    """Build the registered env `name`; returns (env, default params).

    `time_limit`: None keeps the env's own limit (CartPole 500, LunarLander and MuJoCo 1000), N truncates
    after N steps, 0 removes the limit. Other options are the factory's keyword arguments; one it does
    not take raises ValueError naming the env.
    """
    with quiet_libraries(mujoco=family(name) == "brax"):
        factory = _factory(name)
        _quiet_mujoco()  # imported with the env's module: before the factory compiles its XML
        try:
            env = factory(**options)
        except TypeError as err:
            if not options:
                raise
            raise ValueError(f"env={name} takes no option {', '.join(sorted(options))} ({err}).") from None
        except OSError as err:
            download = _failed_download(err)
            if download is None:
                raise
            raise ValueError(f"env={name} could not be made: downloading {download} failed "
                             f"({_reason(err)}); the env needs it once (it is kept on disk).") from None
    if not isinstance(env, Environment):
        raise ValueError(f"env={name}: its factory returned {type(env).__name__}, not a possjax.envs.Environment "
                         "(a subclass of it with `spec`, `reset_env` and `step_env`).")
    if time_limit is not None:
        if time_limit < 0:
            raise ValueError(f"env.time_limit must be null, 0 (no limit) or a positive number of steps, got {time_limit}.")
        env.spec = dataclasses.replace(env.spec, max_episode_steps=time_limit or NO_TIME_LIMIT)
    return env, env.default_params


def options(env_cfg) -> dict:
    """The `make` keyword arguments of an `env` config (a mapping): every key but `name`."""
    return {k: v for k, v in dict(env_cfg).items() if k != "name"}


def built(names) -> dict[str, Environment]:
    """Each env of `names` that builds with its default options, by name; one that cannot (e.g. a factory
    registered in code that needs arguments) is left out. This serves listings in error messages, so nothing an
    env warns while it is built here is shown: it is not the env the user asked for."""
    found = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in names:
            try:
                found[name] = make(name)[0]
            except Exception:  # noqa: BLE001 - an env that cannot be built is not listed
                continue
    return found


# What the libraries behind some envs print or warn on every use, known to be harmless, silenced here and nowhere
# else (`quiet_libraries`); everything else they print or warn gets through.
HARMLESS_PRINTS = (
    "Failed to import warp:",  # mujoco.mjx imports its optional GPU backend (NVIDIA Warp) and prints when it is absent
    "Failed to import mujoco_warp:",
)
HARMLESS_WARNINGS = (
    # brax's banner, on every model it loads: the pipelines possjax uses are the ones it ships
    "Brax System, piplines and environments are not actively being maintained",
    # brax's own use of an MJX field MuJoCo renamed
    "Accessing `contact` directly from `Data` is deprecated",
)
HARMLESS_MUJOCO = (
    # half_cheetah.xml is Gymnasium's model, which sets its total mass this way: the same masses either way
    "compiler attribute 'settotalmass' is deprecated",
)


@contextlib.contextmanager
def quiet_libraries(mujoco: bool = False):
    """The block without the known-harmless output of the env libraries (`HARMLESS_*`); with `mujoco`, MuJoCo
    is imported first, so its warnings are handled from its first model on (`_quiet_mujoco`)."""
    printed = io.StringIO()
    with warnings.catch_warnings():
        for message in HARMLESS_WARNINGS:
            warnings.filterwarnings("ignore", message=re.escape(message))
        try:
            with contextlib.redirect_stdout(printed):
                _quiet_mujoco(load=mujoco)
                yield
        finally:
            _quiet_mujoco()
            sys.stdout.write("".join(line for line in printed.getvalue().splitlines(keepends=True)
                                     if not line.startswith(HARMLESS_PRINTS)))


def _quiet_mujoco(load: bool = False) -> None:
    """MuJoCo's warnings as Python warnings, without the harmless ones, once MuJoCo is imported. Its own handler
    prints them and appends them to MUJOCO_LOG.TXT in the current folder, whatever the command."""
    if not load and "mujoco" not in sys.modules:
        return
    try:
        import mujoco
    except ImportError:
        return
    if mujoco.get_mju_user_warning() is None:  # one of the user's own stays
        mujoco.set_mju_user_warning(_mujoco_warning)


def _mujoco_warning(message: str) -> None:
    if message.startswith(HARMLESS_MUJOCO):
        return
    try:
        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)
    except Exception:  # noqa: BLE001 - warnings as errors: a C callback cannot raise, so it is printed
        print(f"MuJoCo warning: {message}", file=sys.stderr)


def _failed_download(err: OSError) -> str | None:
    """The address an env's factory failed to download (the `url` its urllib call had), or None: not a download."""
    frame = err.__traceback__
    found = None
    while frame is not None:
        url = frame.tb_frame.f_locals.get("url", frame.tb_frame.f_locals.get("fullurl"))
        url = getattr(url, "full_url", url)  # a urllib Request
        if isinstance(url, str) and "://" in url:
            found = url
        frame = frame.tb_next
    return found if found is not None or not isinstance(err, urllib.error.URLError) else "a file"


def _reason(err: OSError) -> str:
    reason = getattr(err, "reason", None) or err
    return getattr(reason, "strerror", None) or str(reason)
