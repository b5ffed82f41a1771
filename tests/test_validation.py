"""Every config key has a range, and a value outside it is refused before anything runs."""

import copy
import functools

import jax
import pytest
import yaml
from omegaconf import OmegaConf

from possjax import ConfigError, compose_config, train
from possjax.config import CONFIG_DIR
from possjax import agents, conf
from possjax import hyper
from possjax.validation import RULES, algo_rules, check_values
from possjax.rules import Choice, Flag, Integer, Real, Text

ALGOS = sorted(p.stem for p in (CONFIG_DIR / "algo").glob("*.yaml"))
ENVS = sorted(p.stem for p in (CONFIG_DIR / "env").glob("*.yaml"))
LOGGERS = sorted(p.stem for p in (CONFIG_DIR / "logger").glob("*.yaml"))
ENV_FOR = {"ddpg": "hopper", "zerostep": "hopper", "onestep": "hopper", "atomic": "two_state"}
ENV_OF_KIND = {"brax": "brax/inverted_pendulum", "gymnax": "gymnax/Acrobot-v1"}  # files of a kind of env name: one of it


def keys_of(tree, prefix=""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from keys_of(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}"


@functools.lru_cache(maxsize=None)
def default_config(algo, env=None):
    return compose_config([f"algo={algo}", f"env={env or ENV_FOR.get(algo, 'cartpole')}"])


def env_keys(env):
    return {f"env.{k}" for k in OmegaConf.load(CONFIG_DIR / "env" / f"{env}.yaml")}


def config_with(key):
    """A default config that has `key`: an algo's or a logger's, else that of an env whose file sets it."""
    for cfg in configs():
        if OmegaConf.select(cfg, key, default="<absent>") != "<absent>":
            return cfg
    file = next(e for e in ENVS if key in env_keys(e))
    return default_config("dqn", ENV_OF_KIND.get(file, file))


@functools.lru_cache(maxsize=None)
def logger_config(logger):
    return compose_config([f"logger={logger}"])


def configs():
    """A config for every algo file and every logger file (each with the others' defaults)."""
    return [default_config(a) for a in ALGOS] + [logger_config(name) for name in LOGGERS]


def config_keys():
    """Every key a user can set: config.yaml's run settings, each algo and logger file's (defaults composed in)
    and each env file's."""
    keys = set().union(*(env_keys(e) for e in ENVS))
    for cfg in configs():
        keys |= set(keys_of(OmegaConf.to_container(cfg)))
    return sorted(keys)


def bad_values(rule):
    """Values just outside a rule, and values of the wrong type."""
    if isinstance(rule, Integer):
        return ["abc", 1.5, True] + ([rule.low - 1] if rule.low is not None else []) + ([] if rule.nullable else [None])
    if isinstance(rule, Real):
        out = ["abc", float("nan"), float("inf")] + ([] if rule.nullable else [None])
        if rule.low is not None:
            out.append(rule.low if rule.low_open else rule.low - 0.5)
        if rule.high is not None:
            out.append(rule.high if rule.high_open else rule.high + 0.5)
        return out
    if isinstance(rule, Flag):
        return ["yes", 1]
    if isinstance(rule, Choice):
        return ["<not a choice>", 3, True] + ([] if rule.nullable else [None])
    assert isinstance(rule, Text)
    return [3] + ([] if rule.nullable else [None])


def test_every_key_of_every_config_file_has_a_rule():
    keys = config_keys()
    assert len(keys) > 40
    run_keys = [k for k in keys if not k.startswith("algo.") or k == "algo.name"]
    rules = {**RULES, **conf.app_rules()}  # an application's keys (the experiments' protocol.name) have theirs
    missing = [k for k in run_keys if k not in rules]
    assert not missing, f"keys without a rule in possjax/validation.py: {missing}"
    # and every rule is a real key (no stale rules; the algo's own keys have theirs in its dataclass)
    assert not [k for k in rules if k not in keys]
    assert not [k for k in RULES if k.startswith("algo.") and k != "algo.name"]


@pytest.mark.parametrize("algo", ALGOS)
def test_the_algo_keys_are_its_dataclass_fields(algo):
    """Each algo's keys are exactly the fields of its config dataclass, each with a rule."""
    composed = [k for k in keys_of(OmegaConf.to_container(default_config(algo).algo)) if k != "name"]
    assert composed == list(hyper.fields(agents.config_class(algo)))
    assert list(algo_rules(algo)) == [f"algo.{k}" for k in composed]


def test_the_yaml_files_are_generated_from_the_dataclasses(tmp_path):
    """possjax/conf/algo/*.yaml are written by `python -m possjax.agents` from the dataclasses."""
    assert sorted(ALGOS) == agents.names(), "an algo without a yaml file, or a yaml file without an algo"
    stale = [path.name for path in agents.write_yaml(tmp_path)
             if path.read_text() != (CONFIG_DIR / "algo" / path.name).read_text()]
    assert not stale, (f"possjax/conf/algo/{', '.join(stale)} differ from the config dataclasses: regenerate "
                       "them with `PYTHONPATH=. python -m possjax.agents` (edit the dataclass, not the yaml)")


@pytest.mark.parametrize("algo", ALGOS)
def test_defaults_are_accepted(algo):
    check_values(default_config(algo))
    for file in [*(CONFIG_DIR / "algo").glob("*.yaml"), *(CONFIG_DIR / "logger").glob("*.yaml")]:
        yaml.safe_load(file.read_text())  # the files parse as YAML with their comments


@pytest.mark.parametrize("logger", LOGGERS)
def test_logger_defaults_are_accepted(logger):
    check_values(logger_config(logger))


RULE_CASES = [(None, key, rule) for key, rule in sorted(RULES.items())] + [
    (algo, key, rule) for algo in ALGOS for key, rule in algo_rules(algo).items()]


@pytest.mark.parametrize("algo, key, rule", RULE_CASES, ids=[f"{a}-{k}" if a else k for a, k, _ in RULE_CASES])
def test_a_value_outside_the_range_is_refused_naming_the_key(algo, key, rule):
    base = default_config(algo) if algo else config_with(key)
    for value in bad_values(rule):
        cfg = copy.deepcopy(base)
        OmegaConf.update(cfg, key, value)
        with pytest.raises(ConfigError, match=rf"^{key.replace('.', r'[.]')} must be "):
            check_values(cfg)


@pytest.mark.parametrize("overrides, message", [
    (["algo.lr=-1"], r"algo.lr must be a number > 0, got -1"),
    (["algo.gamma=1.5"], r"algo.gamma must be a number in \[0, 1\], got 1.5"),
    (["algo.hidden=-5"], r"algo.hidden must be a positive integer, got -5"),
    (["num_seeds=abc"], r"num_seeds must be a positive integer, got 'abc'"),
    (["algo=pdqn", "algo.var_floor=0"], r"algo.var_floor must be a number > 0"),
    (["algo=ensemble", "algo.alpha=1.0"], r"algo.alpha must be a number in \[0, 1\), got 1.0"),
    (["env=hopper", "algo=onestep", "algo.quantile_tau=0.5"], r"algo.quantile_tau must be a number in \(0, 0.5\)"),
    (["env=hopper", "algo=onestep", "algo.min_log_std=3"], r"algo.min_log_std \(3\) must be below algo.max_log_std"),
    (["env=two_state", "algo=atomic", "algo.v_min=5.0"], r"algo.v_min \(5.0\) must be below algo.v_max \(5.0\)"),
])
def test_issue_cases_are_refused_before_any_program_is_built(monkeypatch, overrides, message):
    import importlib

    monkeypatch.setattr(importlib.import_module("possjax.programs").ProgramCache, "get",
                        lambda *_: pytest.fail("a program was built for a bad config"))
    with pytest.raises(ConfigError, match=message):
        train(jax.random.PRNGKey(0), compose_config(overrides), progress=False)


def test_an_old_run_config_lacking_a_key_is_completed_from_the_dataclass():
    """A run directory saved before a key existed resumes with that key at its default: the agents read
    `cfg[key]` from `agents.algo_dict`, which completes the saved config from the dataclass."""
    saved = copy.deepcopy(default_config("ensemble"))
    del saved.algo["resample_noise"], saved.algo["weight_floor"]
    algo = agents.algo_dict(saved)
    assert set(algo) == {"name", *hyper.fields(agents.config_class("ensemble"))}
    assert (algo["resample_noise"], algo["weight_floor"]) == (0.01, 0.0)
    check_values(saved)  # a missing key is not a bad value
