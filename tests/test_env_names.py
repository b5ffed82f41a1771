"""env=<name> for envs without a file of their own: how compose_config and the CLI spell them, and refusals."""

import re

import pytest
from omegaconf import OmegaConf

from possjax import ConfigError, compose_config
from possjax.config import expand_env_choice


@pytest.mark.parametrize("overrides, env", [
    (["env=gymnax/Acrobot-v1"], {"name": "gymnax/Acrobot-v1", "time_limit": None}),
    (["env=brax/ant", "env.time_limit=200"], {"name": "brax/ant", "time_limit": 200, "backend": "mjx"}),
    (["env=my_module:make_env", "+env.size=3"], {"name": "my_module:make_env", "time_limit": None, "size": 3}),
    (["env=cartpole"], {"name": "cartpole", "time_limit": None}),
])
def test_each_kind_of_name_composes_with_its_kind_s_keys(overrides, env):
    assert OmegaConf.to_container(compose_config(overrides).env) == env


def test_the_spelling_hydra_composes():
    assert expand_env_choice(["env=gymnax/Acrobot-v1", "algo=dqn"]) == [
        "env=gymnax", "env.name=gymnax/Acrobot-v1", "algo=dqn"]
    assert expand_env_choice(["env=gymnax/Acrobot-v1,gymnax/CartPole-v1"]) == [  # a --multirun sweep
        "env=gymnax", "env.name=gymnax/Acrobot-v1,gymnax/CartPole-v1"]
    assert expand_env_choice(["env=gymnax", "env.name=gymnax/Acrobot-v1"]) == ["env=gymnax", "env.name=gymnax/Acrobot-v1"]
    assert expand_env_choice(["env=cartpole,hopper"]) == ["env=cartpole,hopper"]


FORMS = (r"gymnax/<id> \(any gymnax env, e.g. gymnax/Acrobot-v1\), brax/<name> \(any brax env, e.g. brax/ant\) or "
         r"package.module:function \(a function returning a possjax.envs.Environment\)")


@pytest.mark.parametrize("args, message", [
    (["env=cartpol"], rf"^env=cartpol is not an environment; choose one of cartpole, .*, walker2d, or name one by "
                      rf"{FORMS}.$"),
    (["env=gymnax"], rf"^env=gymnax stands for a kind of env, not one: name it as {FORMS}.$"),
    (["--multirun", "env=cartpole,gymnax/Acrobot-v1"], r"^a sweep over env= takes names of one kind"),
    (["env=brax/ant", "env.backend=gpu"], r"^env.backend must be one of mjx, generalized, positional, spring"),
])
def test_command_line_refusals(args, message):
    from possjax.experiments.run import command_line_problem

    problem = command_line_problem(args)
    assert problem is not None and re.search(message, problem), problem


def test_compose_config_refuses_the_same():
    with pytest.raises(ConfigError, match=r"^env=cartpol is not an environment"):
        compose_config(["env=cartpol"])


def test_run_folders_are_one_path_part_that_names_the_env_and_its_arguments():
    """outputs/<env>-<algo>/: no folder nesting from gymnax/<id>, no colon from package.module:function, and the
    constructor arguments of an open-ended env in the name (one folder per DeepSea size)."""
    from possjax import compose_config
    from possjax.config import run_folder_name

    def name(*overrides):
        cfg = compose_config(list(overrides))
        return run_folder_name(cfg.env, cfg.algo.name)

    assert name("env=cartpole", "algo=dqn") == "cartpole-dqn"
    assert name("env=gymnax/Acrobot-v1") == "gymnax-Acrobot-v1-dqn"
    assert name("env=gymnax/DeepSea-bsuite", "env.size=10", "algo=pdqn") == "gymnax-DeepSea-bsuite-size10-pdqn"
    assert name("env=deep_sea", "env.size=20") == "deep_sea-size20-dqn" and name("env=deep_sea") == "deep_sea-dqn"
    assert name("env=cartpole", "env.time_limit=100") == "cartpole-time_limit100-dqn"
    assert name("env=possjax.envs.gymnax_env:make_gymnax", "env.env_id=Acrobot-v1") == \
        "possjax.envs.gymnax_env-make_gymnax-env_idAcrobot-v1-dqn"
    from pathlib import Path

    hydra = OmegaConf.to_container(OmegaConf.load(Path(__file__).parent.parent / "experiments" / "conf"
                                                  / "config.yaml").hydra, resolve=False)
    assert "possjax.run_folder" in hydra["run"]["dir"] and "possjax.run_folder" in hydra["sweep"]["subdir"]


def test_an_open_envs_keys_are_its_constructors_arguments():
    """env.KEY=V on a gymnax/<id> needs no `+`; one its constructor does not take is refused before any compile."""
    from possjax.config import check_config

    assert compose_config(["env=gymnax/DeepSea-bsuite", "env.size=12"]).env.size == 12
    with pytest.raises(ConfigError, match=r"^env=gymnax/Acrobot-v1 takes no option backend"):
        check_config(compose_config(["env=gymnax/Acrobot-v1", "env.backend=mjx"]))
