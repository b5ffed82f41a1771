"""Episode budgets, the claims evaluator (hand-made results with known verdicts) and one small figure end to end."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from possjax.experiments import claims, reproduce
from possjax import ConfigError, compose_config, train

SMALL = ["env=cartpole", "algo=dqn", "log_every=1000", "eval_every=0", "algo.learning_starts=1000",
         "algo.buffer_size=5000", "algo.batch_size=64"]


# --- episode budgets -----------------------------------------------------------------------------------------

def test_episode_budget_keeps_first_n_and_resumes_identically(tmp_path):
    cfg = compose_config(SMALL + ["total_episodes=150", "checkpoint_every=1000", "eval_every=1000"])
    full = train(jax.random.PRNGKey(3), cfg, tmp_path / "full", progress=False)
    for s in range(3):
        assert len(full.returns(s)) == 150  # every seed exactly its first N episodes, though seeds ran on in lockstep
    assert full.summary["env_steps_per_seed"] % 1000 == 0 and len(full.evals["step"]) > 0

    short = train(jax.random.PRNGKey(3), compose_config(SMALL + ["total_episodes=60", "checkpoint_every=1000"]),
                  tmp_path / "short", progress=False)
    resumed = train(None, compose_config([f"resume={tmp_path / 'short'}", "total_episodes=150"]), tmp_path / "resumed",
                    progress=False)
    for s in range(3):
        assert len(short.returns(s)) == 60
        np.testing.assert_array_equal(resumed.returns(s), full.returns(s))
    with pytest.raises(ConfigError, match="already finished 150 episodes"):
        train(None, compose_config([f"resume={tmp_path / 'resumed'}", "total_episodes=150"]), tmp_path / "again",
              progress=False)
    with pytest.raises(ConfigError, match="total_episodes"):
        train(None, compose_config(SMALL + ["total_episodes=0"]), progress=False)


def test_budget_counts_each_seeds_first_n():
    from possjax.train import Budget

    budget = Budget(total_steps=0, episodes=2)
    episodes = {"seed": np.array([0, 1, 0, 0, 1, 1]), "episode_return": np.arange(6.0)}
    np.testing.assert_array_equal(budget.first(episodes)["episode_return"], [0, 1, 2, 4])
    assert budget.finished(0, np.array([2, 3])) and not budget.finished(10**9, np.array([2, 1]))
    assert Budget(total_steps=5, episodes=None).finished(5, np.zeros(2))


# --- the claims evaluator on hand-made results -------------------------------------------------------------------

def fake_run(env, label, finals, weights=None, metric=None):
    """A RunData whose seeds' returns are constant at `finals` (so every statistic is known)."""
    returns = [np.full(200, v, float) for v in finals]
    updates = {"step": np.repeat([100.0, 200.0], len(finals)), "seed": np.tile(np.arange(len(finals)), 2)}
    if weights is not None:
        for i, w in enumerate(np.asarray(weights, float).T):
            updates[f"weight_{i}"] = np.tile(w, 2)
    if metric is not None:
        updates["disagreement"] = np.tile(np.asarray(metric, float), 2)
    return reproduce.RunData(env, label, 200, returns, [np.arange(1, 201)] * len(finals), updates)


def one(claim, runs):
    (result,) = claims.evaluate(claim, runs)
    return result


def claim(expect, a="^A", b="^B", statistic="final", envs=("e",)):
    return claims.Claim("test", ("f",), "§0", "test", envs, statistic, a, b, expect)


def test_direction_verdicts():
    runs = [fake_run("e", "A1", [100, 102, 98]), fake_run("e", "A2", [101, 99, 100]), fake_run("e", "B", [10, 12, 8])]
    assert one(claim(">"), runs).verdict == "holds"
    assert one(claim("<"), runs).verdict == "contradicted"
    r = one(claim(">"), runs)
    assert r.n_a == 6 and r.n_b == 3 and r.mean_a == pytest.approx(100) and r.diff == pytest.approx(90)
    assert r.low < 90 < r.high
    noisy = [fake_run("e", "A", [100, 0, 50]), fake_run("e", "B", [60, 30, 40])]  # overlapping seeds
    assert one(claim(">"), noisy).verdict == "inconclusive"


def test_equivalence_and_difference_verdicts():
    same = [fake_run("e", "A", [100, 101, 99]), fake_run("e", "B", [100.5, 99.5, 100])]
    assert one(claim("≈"), same).verdict == "holds"
    assert one(claim("≠"), same).verdict == "contradicted"
    apart = [fake_run("e", "A", [100, 101, 99]), fake_run("e", "B", [20, 21, 19])]
    assert one(claim("≈"), apart).verdict == "contradicted"
    assert one(claim("≠"), apart).verdict == "holds"
    assert one(claim("?"), apart).verdict == "reported"


def test_spread_statistic_compares_seed_variance():
    runs = [fake_run("e", "A", [50, 50.5, 49.5]), fake_run("e", "B1", [0, 100, 50]), fake_run("e", "B2", [10, 90, 50])]
    assert one(claim("<", statistic="spread"), runs).verdict == "holds"  # A varies less across seeds
    assert one(claim("<", statistic="spread"), runs[:2]).verdict == "inconclusive"  # 3 seeds against 3: too few


def test_constant_threshold_and_weights():
    collapsed = fake_run("e", "A", [1, 1, 1], weights=[[1, 0.001, 0, 0.002, 0]] * 3)
    kept = fake_run("e", "A", [1, 1, 1], weights=[[1, 0.9, 0.8, 0.95, 0.9], [1, 0.7, 0.9, 0.9, 0.8], [1, 1, 1, 0.9, 0.9]])
    c = claims.Claim("t", ("f",), "§0", "q", ("e",), "nonmax_weight", "^A", 0.05, "<")
    assert one(c, [collapsed]).verdict == "holds"
    assert one(c, [kept]).verdict == "contradicted"


def test_missing_groups_and_envs():
    runs = [fake_run("e", "A", [1, 2, 3])]
    assert one(claim(">"), runs).verdict == "not run"  # no config matches B
    assert claims.evaluate(claim(">", envs=("other",)), runs) == []  # env not reproduced: no row


def test_claims_of_both_protocols_side_by_side():
    c = claim(">")
    paper = claims.evaluate_all([c], [fake_run("e", "A", [100, 102, 98]), fake_run("e", "B", [10, 12, 8])])
    code = claims.evaluate_all([c], [fake_run("e", "A", [10, 12, 8]), fake_run("e", "B", [100, 102, 98])])
    table = claims.side_by_side({"paper": paper, "thesis_code": code})
    row = next(line for line in table.splitlines() if line.startswith("| test |"))
    assert "paper: verdict | thesis_code: A − B" in table
    assert row.index("**holds**") < row.index("**contradicted**")  # paper's column first
    assert reproduce.parse(["fig7_2", "protocol=both"])["protocols"] == ("paper", "thesis_code")
    assert reproduce.run_base(Path("o"), "cartpole", reproduce.DQN, "thesis_code") == Path("o/runs_thesis_code/cartpole/DQN/seeds_3")
    assert reproduce.run_base(Path("o"), "cartpole", reproduce.DQN) == Path("o/runs/cartpole/DQN/seeds_3")  # paper: no prefix
    with pytest.raises(SystemExit, match="protocol must be one of paper, thesis_code or both"):
        reproduce.parse(["fig7_2", "protocol=code"])


def test_every_declared_claim_is_well_formed():
    directions = {">", "<", "≈", "≠", "?"}
    ids = [c.id for c in claims.CLAIMS]
    assert len(ids) == len(set(ids))
    for c in claims.CLAIMS:
        assert c.expect in directions and c.quote and c.section
        for name in c.figures:
            figure = reproduce.FIGURES[name]
            assert set(c.envs) & set(figure.envs), (c.id, name)
            labels = [v.label for v in figure.variants]
            assert any(re.search(c.a, lab) for lab in labels), (c.id, name)
            if isinstance(c.b, str):
                assert any(re.search(c.b, lab) for lab in labels), (c.id, name)
    required = {"mev_beats_logvar", "dqn_beats_possibilistic_stochastic", "ensemble_lower_seed_variance",
                "ensemble_beats_single_sparse_ll", "update_beats_none", "target_little_difference",
                "action_rule_little_difference", "weights_collapse", "model_based_below_ddpg",
                "gaussian_beats_quantile_hopper", "small_radius_better"}
    assert required <= set(ids)


# --- one small figure end to end: runs, resume, figure, table, claims, redraw only -----------------------------

@pytest.fixture(scope="module")
def small_out(tmp_path_factory):
    """figB5 reproduced at scale 0.01 (10 episodes per seed) into a fresh folder: (out, figure folder)."""
    out = tmp_path_factory.mktemp("reproduce")
    return out, reproduce.reproduce("figB5", scale=0.01, out=out, log=lambda m: None)


def test_small_figure_end_to_end(small_out):
    out, folder = small_out
    for name in ("figB5.png", "table.md", "table.csv", "claims.md"):
        assert (folder / name).is_file(), name
    assert "atomic sigma=0.1" in (folder / "table.md").read_text()
    assert "atomic_policy_depends_on_sigma" in (folder / "claims.md").read_text()
    variant = reproduce.FIGURES["figB5"].variants[0]
    base = reproduce.run_base(out, "two_state", variant)
    first = reproduce.attempts(base)
    assert [p.name for p in first] == ["attempt_1"]
    stamp = (first[0] / "metrics.csv").stat().st_mtime_ns

    reproduce.reproduce("figB5", scale=0.01, out=out, log=lambda m: None)  # finished: only redrawn
    assert reproduce.attempts(base) == first and (first[0] / "metrics.csv").stat().st_mtime_ns == stamp

    # A longer budget (as after a kill: the latest checkpoint holds fewer episodes) resumes into the next attempt.
    reproduce.ensure_run(out, "two_state", variant, 100, log=lambda m: None)
    latest = reproduce.attempts(base)[-1]
    assert latest.name == "attempt_2"
    data = reproduce.load_run_data(latest, "two_state", variant.label, 100)
    assert [len(r) for r in data.returns] == [100, 100, 100]
    assert json.loads((base / "wall.json").read_text())["seconds"] > 0


def test_notebook_draws_a_reproduce_folder(small_out, monkeypatch):
    """notebooks/thesis_figures.ipynb runs top to bottom on a tiny reproduce folder (so it cannot rot)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    out, _ = small_out
    root = Path(__file__).resolve().parent.parent
    nb = nbformat.read(root / "notebooks" / "thesis_figures.ipynb", as_version=4)
    monkeypatch.setenv("POSSJAX_REPRODUCE_OUT", str(out))
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(root)}}).execute()
    shown = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert any("image/png" in o.get("data", {}) for o in shown)  # figB5 drawn
    assert any("atomic_policy_depends_on_sigma" in o.get("data", {}).get("text/markdown", "") for o in shown)
    assert (out / "figB5" / "claims.md").is_file()


def test_a_launched_reproduce_runs_the_missing_run_as_a_job_with_the_same_numbers(small_out, tmp_path):
    """`hydra/launcher=joblib`: only the run not yet there becomes a job, into its usual directory, bit for bit."""
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="pip install 'possjax[launchers]'")
    out, _ = small_out
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    variant = reproduce.FIGURES["figB5"].variants[-1]
    shutil.rmtree(reproduce.run_base(copy, "two_state", variant))
    done = subprocess.run([sys.executable, "-m", "experiments.reproduce", "figB5", "scale=0.01", f"out={copy}",
                           "hydra/launcher=joblib"], capture_output=True, text=True, cwd=Path(__file__).parent.parent,
                          timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    (launch,) = (copy / "launches").iterdir()
    jobs = json.loads((launch / "jobs.json").read_text())
    assert [(j["env"], j["label"], j["episodes"]) for j in jobs] == [("two_state", variant.label, 10)]
    (again,) = reproduce.attempts(reproduce.run_base(copy, "two_state", variant))
    (alone,) = reproduce.attempts(reproduce.run_base(out, "two_state", variant))
    for name in ("metrics.csv", "updates.csv", "config.yaml"):
        assert (again / name).read_text() == (alone / name).read_text(), name
    assert (copy / "figB5" / "figB5.png").stat().st_mtime > (out / "figB5" / "figB5.png").stat().st_mtime  # redrawn
