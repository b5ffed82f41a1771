"""Episode budgets, the claims evaluator (hand-made results with known verdicts) and one small figure end to end."""

import json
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


# --- protocols and seeds ---------------------------------------------------------------------------------------

def test_claims_of_both_protocols_side_by_side(capsys):
    from test_claims import JITTER10, SHARED10, claim, run

    c = claim()
    paper = claims.evaluate_all([c], [run("e", "A", SHARED10 + 5 + JITTER10), run("e", "B", SHARED10)])
    code = claims.evaluate_all([c], [run("e", "A", SHARED10 - 5 + JITTER10), run("e", "B", SHARED10)])
    table = claims.side_by_side({"paper": paper, "thesis_code": code})
    row = next(line for line in table.splitlines() if line.startswith("| t |"))
    assert "paper: verdict | paper: parts | thesis_code: verdict" in table
    assert row.index("**supported**") < row.index("**contradicted**")  # paper's column first
    assert reproduce.parse(["fig7_2", "protocol=both"])["protocols"] == ("paper", "thesis_code")
    assert reproduce.run_base(Path("o"), "cartpole", reproduce.DQN, "thesis_code") == Path("o/runs_thesis_code/cartpole/DQN/seeds_3")
    assert reproduce.run_base(Path("o"), "cartpole", reproduce.DQN) == Path("o/runs/cartpole/DQN/seeds_3")
    with pytest.raises(SystemExit):
        reproduce.parse(["fig7_2", "protocol=code"])
    assert "protocol must be one of paper, thesis_code or both, got 'code'" in capsys.readouterr().err


def test_the_thesis_budgets(capsys):
    """§6.3: 5,000 episodes per seed, CartPole-v1 only 1,000 (StochasticCartPole too gets 5,000)."""
    assert reproduce.FIGURES["fig7_1"].episodes("cartpole", 1) == 1000
    for env in ("stochastic_cartpole", "lunar_lander", "sparse_lunar_lander", *reproduce.CONTINUOUS):
        assert reproduce.FIGURES["fig7_2" if env in reproduce.DISCRETE else "fig7_3"].episodes(env, 1) == 5000
    assert reproduce.FIGURES["fig7_1"].episodes("stochastic_cartpole", 0.3) == 1500
    assert reproduce.parse(["fig7_1", "seeds=10"])["seeds"] == 10
    for bad, message in (("seeds=1", "seeds must be an integer of at least 2"), ("scale=0", "scale must be positive"),
                         ("figure=x", "unknown argument(s) figure=x")):
        with pytest.raises(SystemExit):
            reproduce.parse(["fig7_1", bad])
        assert message in capsys.readouterr().err, bad
    with pytest.raises(SystemExit, match="scale must be positive"):
        reproduce.parse(["fig7_1", "scale.cartpole=-1"])
    assert reproduce.parse(["fig7_1", "scale.cartpole=1", "scale=0.5"])["env_scales"] == {"cartpole": 1.0}


# --- one small figure end to end: runs, resume, figure, table, claims, redraw only -----------------------------

@pytest.fixture(scope="module")
def small_out(tmp_path_factory):
    """figB5 reproduced at scale 0.01 (10 episodes per seed) into a fresh folder: (out, figure folder)."""
    out = tmp_path_factory.mktemp("reproduce")
    return out, reproduce.reproduce("figB5", scale=0.01, out=out, log=lambda m: None)


def test_small_figure_end_to_end(small_out):
    out, folder = small_out
    for name in ("figB5.png", "figB5_seeds.png", "table.md", "table.csv", "claims.md"):
        assert (folder / name).is_file(), name
    assert "atomic sigma=0.1" in (folder / "table.md").read_text()
    assert "mean ± sample SD over seeds" in (folder / "table.md").read_text()
    import csv

    for row in csv.DictReader((folder / "table.csv").open()):  # n − 1 in the denominator, not n
        per_seed = np.array(row["per_seed"].split(), float)
        assert abs(float(row["return_final_sample_std"]) - np.std(per_seed, ddof=1)) < 0.1, row
    assert "atomic_policy_depends_on_sigma" in (folder / "claims.md").read_text()
    curve = reproduce.FIGURES["figB5"].curves[0]
    base = reproduce.run_base(out, "two_state", curve)
    first = reproduce.attempts(base)
    assert [p.name for p in first] == ["attempt_1"]
    stamp = (first[0] / "metrics.csv").stat().st_mtime_ns

    reproduce.reproduce("figB5", scale=0.01, out=out, log=lambda m: None)  # finished: only redrawn
    assert reproduce.attempts(base) == first and (first[0] / "metrics.csv").stat().st_mtime_ns == stamp

    # A longer budget (as after a kill: the latest checkpoint holds fewer episodes) resumes into the next attempt.
    reproduce.ensure_run(out, "two_state", curve, 100, log=lambda m: None)
    latest = reproduce.attempts(base)[-1]
    assert latest.name == "attempt_2"
    data = reproduce.load_run_data(latest, "two_state", curve.label, 100)
    assert [len(r) for r in data.returns] == [100, 100, 100]
    assert json.loads((base / "wall.json").read_text())["seconds"] > 0


def test_finished_runs_kept_without_their_checkpoints_are_reused(small_out, tmp_path):
    """The run logs kept in git (reports/runs/, checkpoints left out) serve a figure on a machine that never ran
    them: nothing is trained, the figure is the same; a longer budget starts a new attempt and keeps the old one."""
    out, folder = small_out
    copy = tmp_path / "out"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("checkpoints"))
    assert not list(copy.rglob("checkpoints"))
    again = reproduce.reproduce("figB5", scale=0.01, out=copy, log=lambda m: None if "written" in m else pytest.fail(m))
    assert (again / "claims.json").read_text() == (folder / "claims.json").read_text()
    curve = reproduce.FIGURES["figB5"].curves[0]
    base = reproduce.run_base(copy, "two_state", curve)
    kept = reproduce.attempts(base)
    said = []
    longer = reproduce.ensure_run(copy, "two_state", curve, 300, log=said.append)
    assert reproduce.attempts(base) == [*kept, longer] and (kept[-1] / "metrics.csv").is_file()
    assert "no checkpoint to resume from" in said[0] and "starting" in said[1]
    assert [len(r) for r in reproduce.load_run_data(longer, "two_state", curve.label, 300).returns] == [300, 300, 300]


def test_a_run_with_more_seeds_holds_the_smaller_runs_seeds_bit_for_bit(small_out):
    """seeds=4 starts its own run; its first three seeds are the 3-seed run's (the same keys, one device each), so
    the 3-seed figure may take them from either, and a finished larger run serves a smaller request."""
    out, _ = small_out
    curve = reproduce.FIGURES["figB5"].curves[1]
    four = reproduce.ensure_run(out, "two_state", curve, 10, log=lambda m: None, seeds=4)
    assert four.parent == reproduce.run_base(out, "two_state", curve, seeds=4) and four.parent.name == "seeds_4"
    three = reproduce.attempts(reproduce.run_base(out, "two_state", curve))[-1]
    small, large = (reproduce.load_run_data(r, "two_state", curve.label, 10, seeds=3) for r in (three, four))
    assert large.seeds_run == 4 and large.num_seeds == small.num_seeds == 3
    for a, b in zip(small.returns, large.returns):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(small.updates["loss"], large.updates["loss"])
    shutil.rmtree(three.parent)  # with only the 4-seed run left, a 3-seed request reuses it: nothing is trained
    assert reproduce.ensure_run(out, "two_state", curve, 10, log=lambda m: pytest.fail(m)) == four
    assert reproduce.seed_set(reproduce.figure_data(out, reproduce.FIGURES["figB5"], {"two_state": 0.01})[1:2]) \
        == "3 seeds, 0–2 (the first 3 of runs with 4 seeds)"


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


def test_notebook_shows_the_reports_as_committed(monkeypatch):
    """Without POSSJAX_REPRODUCE_OUT the notebook shows reports/ read-only: every figure folder's claims, exactly as
    committed (the files summary.md is written from), so no verdict it shows can be stale; none is saved with it."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    root = Path(__file__).resolve().parent.parent
    nb = nbformat.read(root / "notebooks" / "thesis_figures.ipynb", as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "committed with outputs"
    monkeypatch.delenv("POSSJAX_REPRODUCE_OUT", raising=False)
    reports = root / "reports"
    before = {p: p.stat().st_mtime_ns for p in reports.glob("*/claims.md")}
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(root)}}).execute()
    shown = [o.get("data", {}).get("text/markdown", "") for c in nb.cells if c.cell_type == "code"
             for o in c.get("outputs", [])]
    for name in ("fig7_1", "fig7_2", "fig7_3", "figB2", "figB3", "figB5", "figB6", "conclusions"):
        for folder in (reports / name, reports / f"{name}_10seeds"):
            if (folder / "claims.md").is_file():
                assert (folder / "claims.md").read_text() in shown, folder
    assert {p: p.stat().st_mtime_ns for p in reports.glob("*/claims.md")} == before  # nothing redrawn


def test_a_launched_reproduce_runs_the_missing_run_as_a_job_with_the_same_numbers(small_out, tmp_path):
    """`hydra/launcher=joblib`: only the run not yet there becomes a job, into its usual directory, bit for bit."""
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="pip install 'possjax[launchers]'")
    out, _ = small_out
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    curve = reproduce.FIGURES["figB5"].curves[-1]
    shutil.rmtree(reproduce.run_base(copy, "two_state", curve))
    done = subprocess.run([sys.executable, "-m", "experiments.reproduce", "figB5", "scale=0.01", f"out={copy}",
                           "hydra/launcher=joblib"], capture_output=True, text=True, cwd=Path(__file__).parent.parent,
                          timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    (launch,) = (copy / "launches").iterdir()
    jobs = json.loads((launch / "jobs.json").read_text())
    assert [(j["env"], j["label"], j["episodes"]) for j in jobs] == [("two_state", curve.label, 10)]
    (again,) = reproduce.attempts(reproduce.run_base(copy, "two_state", curve))
    (alone,) = reproduce.attempts(reproduce.run_base(out, "two_state", curve))
    for name in ("metrics.csv", "updates.csv", "config.yaml"):
        assert (again / name).read_text() == (alone / name).read_text(), name
    assert (copy / "figB5" / "figB5.png").stat().st_mtime > (out / "figB5" / "figB5.png").stat().st_mtime  # redrawn


def test_the_report_summary_lists_each_claim_with_its_verdict(small_out, tmp_path):
    from possjax.experiments import report

    out, folder = small_out
    shutil.copytree(folder, tmp_path / "figB5_10seeds")  # a seed set an earlier reproduction left in `to`
    shutil.copytree(folder, tmp_path / "beyond_resample")  # beyond the thesis: copied, not a thesis claim
    report.main([f"out={out}", f"to={tmp_path}"])
    result = next(r for r in json.loads((folder / "claims.json").read_text())
                  if r["claim"]["id"] == "atomic_policy_depends_on_sigma")
    lines = (tmp_path / "summary.md").read_text().splitlines()
    assert any("| figB5 |" in line and "(10)" in line for line in lines), "the earlier seed set keeps its rows"
    shutil.rmtree(tmp_path / "figB5_10seeds")
    lines = report.summary(tmp_path).splitlines()
    assert not any("| beyond_resample |" in line for line in lines), "a hypothesis beyond the thesis is not its claim"
    larger = tmp_path / "figB5_10seeds"  # a larger seed set that did not run the claim's env: the 3 seeds judge it
    shutil.copytree(folder, larger)
    unrun = [{**r, "verdict": "not run", "parts": []} for r in json.loads((folder / "claims.json").read_text())]
    (larger / "claims.json").write_text(json.dumps(unrun))
    text = report.summary(tmp_path)
    assert "**not run** (10)" not in text and "(the same)" in text
    row = next(line for line in lines if "atomic_policy" in line and "| figB5 |" in line)
    assert f"**{result['verdict']}** (3)" in row and "two_state 10 (1% of the thesis's)" in row
    assert (tmp_path / "figB5" / "figB5.png").is_file() and (tmp_path / "figB5" / "claims.md").is_file()
    with pytest.raises(SystemExit, match="unknown argument"):
        report.main(["where=x"])


def test_bootstrap_band_brackets_the_mean_curve():
    """The band of the seeds-figure: a resample mean of identical seeds is the curve itself; otherwise the band
    holds the mean and stays within the seeds' range."""
    curve = np.linspace(-100, 200, 50)
    low, high = reproduce.bootstrap_band(np.stack([curve] * 3))
    np.testing.assert_allclose(low, curve)
    np.testing.assert_allclose(high, curve)
    curves = np.random.default_rng(0).normal(size=(5, 40)).cumsum(axis=1)
    low, high = reproduce.bootstrap_band(curves)
    assert np.all(low <= curves.mean(0) + 1e-12) and np.all(curves.mean(0) <= high + 1e-12)
    assert np.all(curves.min(0) <= low) and np.all(high <= curves.max(0)) and np.any(high - low > 0.1)
