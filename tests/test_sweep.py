"""Sweeps: numeric hyperparameters vmapped in one compiled program, each variant an ordinary run directory.

One tiny CartPole DQN config, 2 learning rates × 2 seeds: 4 lanes, the 4 CPU devices conftest.py gives.
Two programs are compiled, the sweep's (4 lanes) and the runs' alone (2 lanes, once for both rates: the
rate is an input of the program); resuming reuses them.
"""

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest
from omegaconf import OmegaConf

from possjax import ConfigError, agents, checkpoint, compose_config, sweep, train, train_sweep
from possjax.agents.base import SET
from possjax.types import Transition
from possjax.envs import EnvSpec
from possjax.experiments import reproduce
from possjax.experiments.plot import find_runs, labels
from possjax.sweep import variants
from test_train_loggers import as_float32, csv_series, tensorboard_series

try:  # private, for the completeness check of READ_ONLY_WITH only (test_read_only_with_is_what_the_agent_reads)
    from jax._src.interpreters.partial_eval import dce_jaxpr
except ImportError:  # pragma: no cover - moved in a later JAX
    dce_jaxpr = None

ROOT = Path(__file__).resolve().parent.parent
TINY = ["env=cartpole", "algo=dqn", "num_seeds=2", "log_every=1000", "eval_every=0", "checkpoint_every=1000",
        "keep_checkpoints=3", "algo.learning_starts=0", "algo.buffer_size=2000", "algo.batch_size=32",
        "algo.hidden=32"]
RATES = (0.001, 0.003)
HAVE_TENSORBOARD = all(importlib.util.find_spec(p) for p in ("tensorboardX", "tensorboard"))  # possjax[tensorboard]
NAMES = ("0-lr=0.001", "1-lr=0.003")


def read(path):
    with open(path) as f:
        return list(csv.reader(f))


def rows_upto(path, step):
    header, *rows = read(path)
    return [header] + [r for r in rows if int(r[0]) <= step]


def state_at(run_dir, step):
    """The leaves of a run's checkpoint at `step`, as saved."""
    saved = ocp.PyTreeCheckpointer().restore(dict(checkpoint.completed(run_dir))[step].resolve() / "state")
    return [np.asarray(saved[k]) for k in sorted(saved)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The sweep (stopped at 2000 steps) and each learning rate run alone (3000 steps)."""
    base = tmp_path_factory.mktemp("sweep")
    swept = train_sweep(jax.random.PRNGKey(0), compose_config(TINY + ["total_steps=2000", "sweep.algo.lr=[0.001,0.003]"]),
                        base / "sweep", progress=False)
    alone = [train(jax.random.PRNGKey(0), compose_config(TINY + [f"algo.lr={lr}", "total_steps=3000"]),
                   base / f"alone_{lr}", progress=False) for lr in RATES]
    return base, swept, alone


def test_each_variant_is_its_run_alone(runs):
    base, swept, _ = runs
    for name, lr, result in zip(NAMES, RATES, swept):
        variant, alone = base / "sweep" / name, base / f"alone_{lr}"
        assert result.variant == {"algo.lr": lr}
        for file in ("metrics.csv", "updates.csv"):
            assert read(variant / file) == rows_upto(alone / file, 2000), (name, file)
        chex.assert_trees_all_equal(state_at(variant, 2000), state_at(alone, 2000), strict=True)
    # the lanes really trained with different rates
    assert read(base / "sweep" / NAMES[0] / "updates.csv") != read(base / "sweep" / NAMES[1] / "updates.csv")


def test_a_sweep_is_a_folder_of_ordinary_runs(runs):
    base, _, _ = runs
    sweep_dir = base / "sweep"
    assert sorted(p.name for p in sweep_dir.iterdir()) == [".lock", *NAMES, "sweep.json", "sweep.yaml"]
    assert OmegaConf.load(sweep_dir / "sweep.yaml").sweep.algo.lr == list(RATES)
    for name, lr in zip(NAMES, RATES):
        run = sweep_dir / name
        for file in ("config.yaml", "metrics.csv", "updates.csv", "summary.json"):
            assert (run / file).is_file(), (name, file)
        cfg = OmegaConf.load(run / "config.yaml")
        assert cfg.algo.lr == lr and not cfg.sweep and cfg.num_seeds == 2
        assert [s for s, _ in checkpoint.completed(run)] == [1000, 2000]
    # experiments.plot and experiments.table read the sweep's folder as its runs, named by what differs;
    # experiments.reproduce reads a variant as any run
    assert labels(find_runs([str(sweep_dir)])) == ["cartpole/dqn lr=0.001", "cartpole/dqn lr=0.003"]
    data = reproduce.load_run_data(sweep_dir / NAMES[1], "cartpole", "lr=0.003", episodes=10)
    assert data.num_seeds == 2 and np.all(np.isfinite(data.final())) and "loss" in data.updates


def test_resume_the_whole_sweep_or_one_variant(runs, tmp_path):
    """The sweep stopped at 2000; continued to 3000 as a whole (with logger=tensorboard: each variant its own
    events, equal to its CSVs), or one variant alone, it is the 3000-step run."""
    base, _, alone = runs
    logger = ["logger=tensorboard"] if HAVE_TENSORBOARD else []
    resumed = train_sweep(None, compose_config([f"resume={base / 'sweep'}", "total_steps=3000", *logger]),
                          tmp_path / "all", progress=False)
    one = train(None, compose_config([f"resume={base / 'sweep' / NAMES[1]}", "total_steps=3000"]), tmp_path / "one",
                progress=False)
    cases = [(resumed[0], tmp_path / "all" / NAMES[0], 0), (resumed[1], tmp_path / "all" / NAMES[1], 1),
             (one, tmp_path / "one", 1)]
    for result, run, rate in cases:
        chex.assert_trees_all_equal(result.state, alone[rate].state, strict=True)
        for file in ("metrics.csv", "updates.csv"):
            assert read(run / file) == read(base / f"alone_{RATES[rate]}" / file), (run, file)
    assert OmegaConf.load(tmp_path / "all" / NAMES[0] / "config.yaml").resume == str(base / "sweep" / NAMES[0])
    for name in NAMES if HAVE_TENSORBOARD else ():  # the carried-over rows too, as for a resumed run alone
        assert tensorboard_series(tmp_path / "all" / name, 2) == as_float32(csv_series(tmp_path / "all" / name)), name
    assert not (tmp_path / "all" / "tensorboard").exists() and not (tmp_path / "one" / "tensorboard").exists()


@pytest.mark.parametrize("overrides, message", [
    (["sweep.algo.hidden=[32,64]"], r"algo.hidden shapes the compiled program .*use --multirun instead: "
                                    r"python -m experiments.run --multirun algo.hidden=32,64"),
    (["sweep.algo.batch_size=[16,32]"], r"algo.batch_size shapes the compiled program"),
    (["algo=pdqn", "sweep.algo.action_selection=[mev,logvar]"], r"algo.action_selection shapes the compiled program"),
    (["sweep.total_steps=[1000,2000]"], r"only the algo's numeric hyperparameters .* --multirun total_steps=1000,2000"),
    (["sweep.algo.max_grad_norm=[null,1.0]"], r"null switches algo.max_grad_norm's code path"),
    (["sweep.algo.lr=0.01"], r"sweep.algo.lr must be a list of values"),
    (["sweep.algo.lr=[0.01,0.01]"], r"repeats a value"),
    (["sweep.algo.beta=[0.1,0.2]"], r"algo=dqn has no key 'beta'"),
    (["sweep.algo.tau=[0.5,0]"], r"sweep variant 1-tau=0: algo.tau must be a number in \(0, 1\], got 0"),
])
def test_what_cannot_be_swept_is_refused_before_anything_runs(monkeypatch, overrides, message):
    monkeypatch.setattr(importlib.import_module("possjax.programs").ProgramCache, "get",
                        lambda *_: pytest.fail("a program was built for a refused sweep"))
    with pytest.raises(ConfigError, match=message):
        train_sweep(None, compose_config(TINY + ["total_steps=2000", *overrides]), progress=False)


def test_grid_order_names_and_the_plain_train_refusal():
    cfg = compose_config(["sweep.algo.lr=[0.001,0.0003]", "sweep.algo.tau=[0.05,0.01]"])
    grid = variants(cfg)
    assert [v.name for v in grid] == ["0-lr=0.001,tau=0.05", "1-lr=0.001,tau=0.01", "2-lr=0.0003,tau=0.05",
                                      "3-lr=0.0003,tau=0.01"]
    assert [(v.cfg.algo.lr, v.cfg.algo.tau) for v in grid] == [(0.001, 0.05), (0.001, 0.01), (0.0003, 0.05),
                                                              (0.0003, 0.01)]
    with pytest.raises(ConfigError, match="run it with possjax.train_sweep"):
        train(None, cfg, progress=False)


def test_cli_refuses_a_shape_changing_sweep_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "experiments.run", "sweep.algo.layers=[1,2]",
                          f"hydra.run.dir={tmp_path / 'refused'}"], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: sweep.algo.layers: algo.layers shapes the compiled program or picks its code path (sizes, layer "
        "counts, schedules, action rules, losses: anything but a number used in arithmetic), so its values cannot "
        "share one program; use --multirun instead: python -m experiments.run --multirun algo.layers=1,2."]
    assert not (tmp_path / "refused").exists()


# ---------------------------------------------------------------- keys the config's code path never reads

BETA_REFUSAL = ("sweep.algo.beta: algo=pdqn reads beta only with algo.action_selection=logvar or std (this config "
                "has mev), so every variant would be the same run; add algo.action_selection=logvar.")


def test_a_sweep_over_a_key_the_code_path_never_reads_is_refused(monkeypatch, tmp_path):
    """pdqn reads β only in its logvar and std action rules: under the default mev the variants would be one run."""
    monkeypatch.setattr(importlib.import_module("possjax.programs").ProgramCache, "get",
                        lambda *_: pytest.fail("a program was built for a refused sweep"))
    cfg = compose_config(TINY + ["algo=pdqn", "total_steps=2000", "sweep.algo.beta=[0.25,0.5]"])
    with pytest.raises(ConfigError) as refused:
        train_sweep(None, cfg, run_dir=tmp_path / "sweep", progress=False)
    assert str(refused.value) == BETA_REFUSAL
    assert not (tmp_path / "sweep").exists()


def test_the_option_named_makes_the_sweep_count():
    grid = variants(compose_config(TINY + ["algo=pdqn", "algo.action_selection=logvar", "sweep.algo.beta=[0.25,0.5]"]))
    assert [v.name for v in grid] == ["0-beta=0.25", "1-beta=0.5"]
    assert [v.cfg.algo.beta for v in grid] == [0.25, 0.5]
    # a key that reads another swept key: the patience counts because resample_below is swept with it
    grid = variants(compose_config(["algo=ensemble", "sweep.algo.resample_below=[0.1]",
                                    "sweep.algo.resample_patience=[10,20]"]))
    assert [v.name for v in grid] == ["0-resample_below=0.1,resample_patience=10",
                                      "1-resample_below=0.1,resample_patience=20"]


@pytest.mark.parametrize("overrides, message", [
    (["algo=ensemble", "sweep.algo.resample_patience=[10,20]"],
     "sweep.algo.resample_patience: algo=ensemble reads resample_patience only with algo.resample_below set (this "
     "config has null), so every variant would be the same run; set algo.resample_below to a number."),
    (["algo=mv_ensemble", "algo.loss=nll", "algo.possibility_update=none", "sweep.algo.var_floor=[0.01,0.1]"],
     "sweep.algo.var_floor: algo=mv_ensemble reads var_floor only with algo.loss=kl or w2, or with "
     "algo.possibility_update=bayes, ema or avg_likelihood_ema (this config has loss=nll, possibility_update=none), "
     "so every variant would be the same run; add algo.loss=kl."),
    (["algo=ddpg", "algo.critic_lr=0.001", "sweep.algo.actor_lr=[0.001,0.0001]", "sweep.algo.lr=[0.001,0.01]"],
     "sweep.algo.lr: algo=ddpg reads lr only with algo.actor_lr=null, or with algo.critic_lr=null (this config has "
     "actor_lr swept, critic_lr=0.001), so every variant would be the same run; add algo.critic_lr=null."),
    (["algo=onestep", "sweep.algo.actor_lr=[0.001]", "sweep.algo.critic_lr=[0.001]", "sweep.algo.model_lr=[0.001]",
      "sweep.algo.reward_lr=[0.001]", "sweep.algo.lr=[0.001,0.01]"],
     "sweep.algo.lr: algo=onestep reads lr only with algo.actor_lr=null, or with algo.critic_lr=null, or with "
     "algo.model_lr=null, or with algo.reward_lr=null (this config has actor_lr swept, critic_lr swept, model_lr "
     "swept, reward_lr swept), so every variant would be the same run; drop sweep.algo.lr."),
    (["algo=pdqn", "protocol=thesis_code", "algo.action_selection=logvar", "sweep.algo.var_floor=[0.01,0.1]"],
     "sweep.algo.var_floor: algo=pdqn reads var_floor only with algo.loss=kl or w2 (this config has mse_var), so "
     "every variant would be the same run; add algo.loss=kl."),
])
def test_the_refusal_names_the_option_that_would_make_the_key_count(overrides, message):
    with pytest.raises(ConfigError) as refused:
        variants(compose_config(overrides))
    assert str(refused.value) == message


def test_a_key_declared_never_read_is_refused(monkeypatch):
    monkeypatch.setattr(agents.get("dqn"), "READ_ONLY_WITH", {"tau": {}})
    with pytest.raises(ConfigError) as refused:
        variants(compose_config(["sweep.algo.tau=[0.05,0.01]"]))
    assert str(refused.value) == "sweep.algo.tau: algo=dqn never reads tau, so every variant would be the same run."


# The completeness check: trace each agent's functions with the numeric hyperparameters as arguments, drop
# what no output needs (dead-code elimination), and compare the inputs left unread with READ_ONLY_WITH.
# Abstract shapes only: nothing is compiled or run. Tiny networks; hand-made specs (no env is built).
SMALL = {"hidden": 8, "batch_size": 4, "buffer_size": 16}
DISCRETE = EnvSpec(name="box", obs_shape=(3,), max_episode_steps=10, num_actions=2)
SPECS = {"atomic": EnvSpec(name="tabular", obs_shape=(2,), max_episode_steps=10, num_actions=2),
         **dict.fromkeys(("ddpg", "zerostep", "onestep"),
                         EnvSpec(name="box", obs_shape=(3,), max_episode_steps=10, action_low=(-1.0, -1.0),
                                 action_high=(1.0, 1.0)))}
READ_CASES = [(name, ()) for name in agents.names()] + [  # every algo at its defaults, then the other paths
    ("pdqn", ("algo.action_selection=std", "algo.loss=nll")),  # beta read, var_floor not
    ("ensemble", ("algo.possibility_update=bayes", "algo.resample_below=0.1", "algo.max_grad_norm=1.0")),
    ("mv_ensemble", ("algo.action_selection=mean", "algo.loss=mse_var", "algo.possibility_update=none")),
    ("mv_ensemble", ("algo.loss=nll", "algo.possibility_update=avg_likelihood_ema")),  # var_floor via ℓ_i
    ("ddpg", ("algo.actor_lr=0.001", "algo.critic_lr=0.001", "algo.target_update=episode")),  # tau in episode_end
    ("onestep", ("algo.state_model=quantile", "algo.plan_probability=0.1")),
    ("zerostep", ("algo.actor_lr=0.001", "algo.critic_lr=0.001", "algo.model_lr=0.001", "algo.reward_lr=0.001")),
]


def abstract(x):
    return jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x))


def used_inputs(fn, args, live_outputs=None) -> list[bool]:
    """For every leaf of `args`: whether the outputs of `fn` that count (`live_outputs(out)`, flat; None: all) use it."""
    closed, out = jax.make_jaxpr(fn, return_shape=True)(*args)
    live = [True] * len(jax.tree.leaves(out)) if live_outputs is None else live_outputs(out)
    try:
        _, used = dce_jaxpr(closed.jaxpr, live)
    except TypeError as err:  # pragma: no cover - its signature changed
        pytest.fail(f"jax._src.interpreters.partial_eval.dce_jaxpr changed in jax {jax.__version__} ({err}); "
                    "update used_inputs in tests/test_sweep.py")
    return used


def never_read(module, spec, algo_cfg) -> set[str]:
    """The hyperparameter inputs (`possjax.sweep.inputs`) no output of training depends on.

    Training is init, then act (exploring, and greedy in evaluation), update, plan and episode_end, the
    last three carrying the agent state. A state leaf counts once an action, a metric or a counted leaf
    of a next state needs it (a fixed point: a value only passed along from state to state counts not).
    """
    hp = {k: abstract(v) for k, v in sweep.inputs(algo_cfg).items()}
    names, n = sorted(hp), len(hp)  # a dict's leaves: its sorted keys
    shape = module.make(spec, algo_cfg)  # which of the optional functions this config has

    def agent(hp):  # the agent of one lane, as possjax.train builds it
        return module.make(spec, {**algo_cfg, **hp})

    key = abstract(jax.random.PRNGKey(0))
    state = jax.eval_shape(lambda hp, key: agent(hp).init(key), hp, key)
    leaves, treedef = jax.tree.flatten(state)
    obs = jax.ShapeDtypeStruct(spec.obs_shape, jnp.float32)
    b = algo_cfg["batch_size"]
    batch = Transition(jax.ShapeDtypeStruct((b, *spec.obs_shape), jnp.float32),
                       jax.ShapeDtypeStruct((b,), jnp.int32) if spec.discrete else
                       jax.ShapeDtypeStruct((b, spec.action_dim), jnp.float32),
                       jax.ShapeDtypeStruct((b,), jnp.float32), jax.ShapeDtypeStruct((b, *spec.obs_shape), jnp.float32),
                       jax.ShapeDtypeStruct((b,), jnp.bool_), jax.ShapeDtypeStruct((b,), jnp.bool_))
    steps = [lambda hp, state, batch, key: agent(hp).update(state, batch, key)]  # each -> (state, metrics)
    if shape.plan is not None:
        steps.append(lambda hp, state, batch, key: agent(hp).plan(state, batch, key))
    if shape.episode_end is not None:
        steps.append(lambda hp, state, batch, key: (agent(hp).episode_end(state), {}))
    read, live = [False] * n, [False] * len(leaves)

    def note(used):
        read[:] = map(max, read, used[:n])
        live[:] = map(max, live, used[n:n + len(leaves)])

    for explore in (True, False):
        note(used_inputs(lambda hp, state, obs, key: agent(hp).act(state, obs, key, explore), (hp, state, obs, key)))
    while True:
        before = list(live)
        for step in steps:
            def counted(out):
                assert jax.tree.structure(out[0]) == treedef, "a step changed the structure of the agent state"
                return live + [True] * len(jax.tree.leaves(out[1]))

            note(used_inputs(step, (hp, state, batch, key), counted))
        if live == before:
            break
    note(used_inputs(lambda hp, key: agent(hp).init(key), (hp, key), lambda _: list(live)))
    return {name for name, r in zip(names, read) if not r}


@pytest.mark.parametrize("name, overrides", READ_CASES, ids=[" ".join((n, *o)) for n, o in READ_CASES])
def test_read_only_with_is_what_the_agent_reads(name, overrides):
    """READ_ONLY_WITH is true and complete: the inputs it calls unread for a config are the ones its traced
    functions never read, no more, no fewer."""
    if dce_jaxpr is None:
        pytest.fail(f"jax._src.interpreters.partial_eval.dce_jaxpr is gone in jax {jax.__version__}; "
                    "update the import at the top of tests/test_sweep.py")
    algo_cfg = OmegaConf.to_container(compose_config([f"algo={name}", *overrides]).algo, resolve=True)
    algo_cfg.update({k: v for k, v in SMALL.items() if k in algo_cfg})
    assert never_read(agents.get(name), SPECS.get(name, DISCRETE), algo_cfg) == set(sweep.unread(algo_cfg))


@pytest.mark.parametrize("name", agents.names())
def test_read_only_with_names_keys_and_options_of_the_algo(name):
    module = agents.get(name)
    assert hasattr(module, "READ_ONLY_WITH"), f"{module.__name__} declares no READ_ONLY_WITH (possjax.agents.base)"
    algo = compose_config([f"algo={name}"]).algo
    for key, condition in module.READ_ONLY_WITH.items():
        assert key in sweep.traced(name), (name, key)
        if key not in algo:  # a key only another algo of the same module has
            continue
        for option, values in condition.items():
            assert option in algo, (name, key, option)
            assert isinstance(values, tuple) and values, (name, key, option)
            assert SET not in values or values == (SET,), (name, key, option)


def test_typed_configs_stack_as_lanes():
    """An algo's typed config is a pytree whose leaves are its traced values (null ones have none): a stack of
    configs is a sweep's lanes, and a vmapped update over it is each config's own update."""
    from dataclasses import replace

    from possjax.agents import dqn
    from possjax.hyper import typed

    spec = EnvSpec(name="probe", obs_shape=(3,), num_actions=2, max_episode_steps=10)
    base = typed(dqn.CONFIGS, {"name": "dqn", "hidden": 8, "batch_size": 4})
    assert jax.tree.leaves(base) == [base.lr, base.gamma, base.epsilon, base.tau]  # max_grad_norm null: no leaf
    lanes = [replace(base, lr=1e-3, gamma=0.9), replace(base, lr=1e-1, gamma=0.5)]
    stacked = jax.tree.map(lambda *x: jnp.asarray(x, jnp.float32), *lanes)
    key = jax.random.PRNGKey(0)
    batch = Transition(jnp.ones((4, 3)), jnp.array([0, 1, 0, 1]), jnp.ones(4), jnp.zeros((4, 3)), jnp.zeros(4, bool),
                       jnp.zeros(4, bool))

    def one(cfg):
        agent = dqn.make(spec, cfg)
        return agent.update(agent.init(key), batch, key)[0].params

    together = jax.vmap(one)(stacked)
    for i, cfg in enumerate(lanes):
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], together), one(cfg), rtol=1e-6)
    assert not np.allclose(*[jax.tree.leaves(together)[0][i] for i in (0, 1)])  # the lanes did differ


def test_points_are_a_sweep_of_named_variants_and_bad_points_are_refused():
    """`train_sweep(..., points=)`: each named point one variant (its run directory's name), values set as given;
    points that could not share one program are refused before anything runs."""
    cfg = compose_config(["env=cartpole", "algo=dqn"])
    found = sweep.point_variants(cfg, {"a": {"algo.lr": 0.01, "algo.tau": 0.1}, "b": {"algo.lr": 0.01, "algo.tau": 0.2}})
    assert [(v.name, v.cfg.algo.lr, v.cfg.algo.tau, dict(v.cfg.sweep)) for v in found] == [
        ("a", 0.01, 0.1, {}), ("b", 0.01, 0.2, {})]  # a repeated lr is no repeated point
    for points, message in [({"a": {"algo.lr": 0.01}, "b": {"algo.tau": 0.1}}, "every point sets the same keys"),
                            ({"a": {"algo.hidden": 32}}, "shapes the compiled program"),
                            ({}, "points is empty"),
                            ({"a": {"algo.lr": -1.0}}, "sweep variant a: algo.lr")]:
        with pytest.raises(ConfigError, match=message):
            sweep.point_variants(cfg, points)
    with pytest.raises(ConfigError, match="not both"):
        train_sweep(None, compose_config(["env=cartpole", "algo=dqn", "sweep.algo.lr=[0.1,0.2]"]),
                    points={"a": {"algo.lr": 0.01}})
