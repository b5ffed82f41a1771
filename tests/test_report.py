"""experiments/report.py: a figure folder judged again from the per-seed values it keeps, and the summary's columns
(numpy only, no training)."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from possjax.experiments import claims, judge, report
from test_claims import run

CONSERVATIVE = [0.31, 0.12, 0.08, 0.27, 0.05, 0.11, 0.02, 0.09, 0.06, 0.14]
INDEPENDENT = [0.52, 0.44, 0.61, 0.23, 0.47, 0.58, 0.36, 0.49, 0.66, 0.39]
OLD_FIELDS = ("name", "expect", "reading", "verdict", "reason", "n", "mean_a", "mean_b", "diff", "low", "high",
              "margin", "p", "p_adj", "decides", "poi", "poi_low", "poi_high")


def old_format(results) -> list[dict]:
    """claims.json as a judge with one test wrote it: no per-seed values, no sign-flip fields."""
    out = []
    for r in results:
        data = dataclasses.asdict(r)
        for key in ("verdict_t", "verdict_flip"):
            data.pop(key)
        for part in data["parts"]:
            part["verdict"] = {k: part["verdict"][k] for k in OLD_FIELDS}
        out.append(data)
    return json.loads(json.dumps(out, default=float))


def figure_folder(tmp_path, finals: dict[str, np.ndarray], found) -> "Path":
    folder = tmp_path / "figB3_10seeds"
    folder.mkdir()
    with (folder / "table.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["env", "config", "per_seed"])
        writer.writeheader()
        for label, values in finals.items():
            writer.writerow({"env": "cartpole", "config": label, "per_seed": " ".join(f"{v:.1f}" for v in values)})
    (folder / "claims.json").write_text(json.dumps(old_format(found), default=float))
    (folder / "claims.md").write_text("# Claims of figB3\n\nFigure B.3. Budget per seed: cartpole 1000 episodes.\n\n"
                                      "old text\n")
    (folder / "scales.json").write_text(json.dumps({"cartpole": 1.0}))
    return folder


def two_claims():
    final = claims.Claim("final_return", ("figB3",), "§0", "q", ("cartpole",), ((r"^ens conservative ",
                                                                                   r"^ens independent "),), ">")
    early = claims.Claim("disagreement", ("figB3",), "§0", "q", ("cartpole",), ((r"^ens conservative ",
                                                                                 r"^ens independent "),), "<",
                         statistic="metric:disagreement", window="early")
    return [final, early]


def test_a_folder_without_per_seed_values_is_judged_again_from_its_table(tmp_path):
    rng = np.random.default_rng(0)
    conservative = 480 + rng.normal(0, 10, 10).round(3)
    independent = conservative - 30 + rng.normal(0, 12, 10).round(3)
    runs = [run("cartpole", "ens conservative none mev", conservative, metrics={"disagreement": CONSERVATIVE}),
            run("cartpole", "ens independent none mev", independent, metrics={"disagreement": INDEPENDENT})]
    found = claims.evaluate_all(two_claims(), runs)  # what the runs themselves give, both tests exact
    folder = figure_folder(tmp_path, {r.label: r.final() for r in runs}, found)
    again = report.rejudge(folder)
    exact = {r.claim.id: r.parts[0].verdict for r in found}
    final, early = (r.parts[0].verdict for r in again)
    # the t test: exactly the runs' own, from the n, mean and interval that claims.json kept
    assert final.p == pytest.approx(exact["final_return"].p, rel=1e-9) and final.p_bounds == ()
    assert early.p == pytest.approx(exact["disagreement"].p, rel=1e-9)
    # the sign-flip test: from table.csv's finals (rounded to 0.1), within bounds that hold the exact p
    assert report.REREAD in final.note and len(final.scores_a) == 10
    low, high = final.p_flip_bounds or (final.p_flip, final.p_flip)
    assert low <= exact["final_return"].p_flip <= high
    # a statistic the folder keeps no per-seed value of: the sign-flip p lies between its floor and 1
    assert math.isnan(early.p_flip) and early.p_flip_bounds == (2 / 1024, 1.0) and report.NOT_KEPT in early.note
    assert early.verdict_flip == judge.UNSETTLED  # 2/1024 × 2 would pass Holm's 0.05, 1 would not
    assert early.verdict == (judge.FRAGILE if early.verdict_t in judge.DECIDED else judge.INCONCLUSIVE)
    text = (folder / "claims.md").read_text()
    assert text.startswith("# Claims of figB3\n\nFigure B.3. Budget per seed") and "old text" not in text
    assert "sign-flip: p / Holm" in text and "Pairing: " in text


def two_claims_folder(tmp_path) -> tuple["Path", list]:
    """A figure folder of `two_claims` judged on two ensembles' returns and disagreements (10 seeds), and the runs."""
    runs = [run("cartpole", "ens conservative none mev", 480 + 10 * np.sin(np.arange(10)),
                metrics={"disagreement": CONSERVATIVE}),
            run("cartpole", "ens independent none mev", 450 + 12 * np.cos(np.arange(10)),
                metrics={"disagreement": INDEPENDENT})]
    return figure_folder(tmp_path, {r.label: r.final() for r in runs}, claims.evaluate_all(two_claims(), runs)), runs


def test_judging_a_folder_again_changes_nothing(tmp_path):
    folder, _ = two_claims_folder(tmp_path)
    report.rejudge(folder)
    first = {name: (folder / name).read_text() for name in ("claims.json", "claims.md")}
    report.rejudge(folder)
    assert {name: (folder / name).read_text() for name in first} == first


def test_a_table_that_does_not_match_the_kept_numbers_is_refused(tmp_path):
    runs = [run("cartpole", "ens conservative none mev", 480 + 10 * np.sin(np.arange(10))),
            run("cartpole", "ens independent none mev", 450 + 12 * np.cos(np.arange(10)))]
    found = claims.evaluate_all(two_claims()[:1], runs)
    folder = figure_folder(tmp_path, {"ens conservative none mev": runs[0].final() + 1.0,
                                      "ens independent none mev": runs[1].final()}, found)
    with pytest.raises(ValueError, match="mean of A"):
        report.rejudge(folder)


def test_a_kept_difference_without_variance_is_judged_exactly(tmp_path):
    """Figure B.5's case from a folder that keeps no per-seed values: an interval of width 0 means every seed's
    difference is the mean, so the sign-flip test is exact (2 × 2^−10), and the t test does not apply."""
    c = claims.Claim("policy", ("figB3",), "§0", "q", ("cartpole",), ((r"^ens conservative ", r"^ens independent "),),
                     "≠", statistic="metric:greedy_action_0")
    runs = [run("cartpole", "ens conservative none mev", np.full(10, 5.0), metrics={"greedy_action_0": np.ones(10)}),
            run("cartpole", "ens independent none mev", np.full(10, 5.0), metrics={"greedy_action_0": np.zeros(10)})]
    folder = figure_folder(tmp_path, {r.label: r.final() for r in runs}, claims.evaluate_all([c], runs))
    (result,) = report.rejudge(folder)
    v = result.parts[0].verdict
    assert (v.p, v.p_flip, v.p_flip_bounds) == (1.0, 2 / 1024, ())
    assert (result.verdict_t, result.verdict_flip, result.verdict) == (judge.INCONCLUSIVE, judge.SUPPORTED,
                                                                       judge.FRAGILE)


def test_the_summary_names_the_deciding_tests_and_the_measured_pairing(tmp_path):
    folder, runs = two_claims_folder(tmp_path)
    report.rejudge(folder)
    text = report.summary(tmp_path)
    assert "| decided by | on seeds 0–2 alone (a subset of the same runs, not a replication) |" in text
    assert "agrees" not in text
    row = next(line for line in text.splitlines() if line.startswith("| [final_return]"))
    assert "(10)" in row and ("| both |" in row or "| t " in row)
    rho = np.corrcoef(*(np.round(r.final(), 1) for r in runs))[0, 1]
    assert f"| figB3_10seeds | cartpole | 10 | 2 | {rho:+.3f} |" in text
    assert "2 verdicts:" in text


def test_a_claim_whose_reading_changed_is_built_again_from_the_table(tmp_path):
    """claims.json holds target_same_stochastic as judged on StochasticCartPole alone; claims.py now names both
    envs of its sentence: the kept part is judged again and the other env's is built from table.csv."""
    current = {c.id: c for c in claims.CLAIMS}["target_same_stochastic"]
    old = dataclasses.replace(current, envs=("stochastic_cartpole",))
    shared = np.linspace(100.0, 300.0, 10)
    jitter = np.array([0.3, -0.2, 0.1, -0.4, 0.2, 0.0, -0.1, 0.4, -0.3, 0.05])
    values = {(env, label): shared + (jitter if "independent" in label else 0.0)
              for env in ("stochastic_cartpole", "sparse_lunar_lander")
              for label in ("ens conservative ema mev", "ens independent ema mev")}
    runs = [run(env, label, x) for (env, label), x in values.items() if env == "stochastic_cartpole"]
    folder = tmp_path / "fig7_2_10seeds"
    folder.mkdir()
    with (folder / "table.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["env", "config", "budget_episodes", "per_seed"])
        writer.writeheader()
        for (env, label), x in values.items():
            writer.writerow({"env": env, "config": label, "budget_episodes": 200,
                             "per_seed": " ".join(f"{v:.1f}" for v in x)})
    kept = claims.evaluate_all([old], runs)
    (folder / "claims.json").write_text(json.dumps([dataclasses.asdict(r) for r in kept], default=float))
    (folder / "scales.json").write_text(json.dumps({"stochastic_cartpole": 1.0, "sparse_lunar_lander": 1.0}))
    results = {r.claim.id: r for r in report.rejudge(folder)}
    r = results["target_same_stochastic"]
    assert r.claim == current and [p.env for p in r.parts] == ["stochastic_cartpole", "sparse_lunar_lander"]
    assert r.parts[0].verdict.scores_a == kept[0].parts[0].verdict.scores_a  # the kept part, exact
    assert r.parts[1].verdict.note == report.REREAD and r.parts[1].verdict.verdict_t
    assert not r.missing
    # declared claims of the figure the folder did not hold, built where its table allows
    assert "dqn_worse_sparse_ll" in results and results["dqn_worse_sparse_ll"].verdict == "not run"
    again = {r.claim.id: r.verdict for r in report.rejudge(folder)}
    assert again == {k: v.verdict for k, v in results.items()}
