"""experiments/claims.py: each thesis sentence declared as the thesis states it, and judged on synthetic runs whose
right verdict is known (numpy only, no training)."""

import dataclasses
import json
import re

import numpy as np
import pytest

from possjax.experiments import claims, judge, report, reproduce

SHARED = np.array([0.0, 150.0, 300.0])  # the per-seed part every config shares (common random numbers)
# Ten seeds, for verdicts that both tests must reach: with 3 the sign-flip test's smallest two-sided p is 0.25.
SHARED10 = np.linspace(0.0, 450.0, 10)
JITTER10 = np.array([0.3, -0.2, 0.1, -0.4, 0.2, 0.0, -0.1, 0.4, -0.3, 0.05])  # so that the differences vary


def run(env, label, per_seed, episodes=200, episode_steps=50, warmup=1000, every=5, metrics=None):
    """A RunData whose seeds return `per_seed` in every episode; `metrics`: updates.csv columns, one value per seed
    (constant over the run) or a function of the row's step."""
    ends = [episode_steps * np.arange(1, episodes + 1) for _ in per_seed]
    steps = np.arange(1000, episodes * episode_steps + 1, 1000, dtype=float)
    updates = {"step": np.repeat(steps, len(per_seed)), "seed": np.tile(np.arange(len(per_seed)), len(steps))}
    for name, value in (metrics or {}).items():
        updates[name] = value(updates["step"]) if callable(value) else np.tile(np.asarray(value, float), len(steps))
    return reproduce.RunData(env, label, episodes, [np.full(episodes, float(v)) for v in per_seed], ends, updates,
                             warmup_steps=warmup, steps_per_update=every, seeds_run=len(per_seed))


def by_id(results):
    return {r.claim.id: r for r in results}


def claim(**fields):
    base = dict(id="t", figures=("f",), section="§0", quote="q", envs=("e",), pairs=(("^A", "^B"),), expect=">")
    return claims.Claim(**{**base, **fields})


# --- declarations: every sentence of the thesis that the report judges, read as it is written ----------------


def test_every_declared_claim_matches_its_figures_runs():
    ids = [c.id for c in claims.CLAIMS]
    assert len(ids) == len(set(ids))
    for c in claims.CLAIMS:
        assert c.expect in {">", "<", "≈", "≠", "≥", "?"} and c.quote and c.section and c.window in claims.WINDOWS
        for name in c.figures:
            figure = reproduce.FIGURES[name]
            assert set(c.envs) & set(figure.envs), (c.id, name)
            labels = [v.label for v in figure.curves]
            for a, b in c.pairs:
                assert any(re.search(a, lab) for lab in labels), (c.id, a)
                assert not isinstance(b, str) or any(re.search(b, lab) for lab in labels), (c.id, b)


@pytest.mark.parametrize("cid, envs, pairs, statistic, window, across, why", [
    ("conservative_quicker_convergence", ("cartpole",), ((claims.CONSERVATIVE, claims.INDEPENDENT),),
     "metric:disagreement", "early", False, "a direction (<), and speed read in the early window"),
    ("ema_slower_possibility_reduction", ("cartpole",), ((claims.EMA, claims.BAYES),), "metric:weight_mean", "early",
     False, "speed of the reduction: the level early on, not the final weight"),
    ("update_beats_none", ("cartpole", "lunar_lander"), ((claims.BAYES, claims.NO_UPDATE),
                                                         (claims.EMA, claims.NO_UPDATE)), "return", "final", False,
     "any update method: Bayes and EMA each, not their average"),
    ("mev_best_deterministic", ("lunar_lander", "sparse_lunar_lander"),
     ((claims.MEV, claims.DQN), (claims.MEV, claims.LOGVAR25), (claims.MEV, claims.LOGVAR50)), "return", "final",
     False, "the best: above each other agent, each β on its own; CartPole excluded as the sentence says"),
    ("dqn_beats_possibilistic_stochastic", ("stochastic_cartpole",),
     ((claims.DQN, claims.MEV), (claims.DQN, claims.LOGVAR25), (claims.DQN, claims.LOGVAR50)), "return", "final",
     False, "each curve, not the three pooled"),
    ("zerostep_below_ddpg", reproduce.CONTINUOUS, ((claims.ZEROSTEP, claims.DDPG),), "return", "final", True,
     "in general: across the four envs; Ch. 8's 'both underperformed' makes no exception of SparseHopper"),
    ("onestep_below_ddpg", reproduce.CONTINUOUS, ((claims.ONESTEP, claims.DDPG),), "return", "final", True,
     "in general: across envs; one-step on its own"),
    ("target_no_consistent_difference", reproduce.DISCRETE, ((claims.CONSERVATIVE, claims.INDEPENDENT),), "return",
     "final", True, "a statement across environments, not four per-env tests"),
    ("ensemble_curves_still_rise", ("lunar_lander", "stochastic_cartpole"), ((claims.ENS, 0.0),), "rise", "final",
     False, "still rising at the end of the budget"),
    ("single_network_plateaus", ("lunar_lander", "stochastic_cartpole"), ((claims.DQN, 0.0),), "rise", "final",
     False, "plateau: no rise at the end"),
    ("update_effect_small_elsewhere", ("stochastic_cartpole", "sparse_lunar_lander"),
     ((claims.BAYES, claims.NO_UPDATE), (claims.EMA, claims.NO_UPDATE)), "return", "final", False,
     "less pronounced: the effect in the other two tasks against the effect in CartPole and LunarLander"),
    ("conservative_better_harder", ("lunar_lander",), ((claims.CONSERVATIVE, claims.INDEPENDENT),), "return", "final",
     False, "the more challenging one: LunarLander-v3, the env that CartPole and 'the other two' leave"),
    ("target_same_stochastic", ("stochastic_cartpole", "sparse_lunar_lander"),
     ((claims.CONSERVATIVE, claims.INDEPENDENT),), "return", "final", False,
     "the other two: both envs, not one"),
    ("mev_beats_logvar_and_dqn", ("cartpole", "lunar_lander", "sparse_lunar_lander"),
     ((claims.MEV, claims.LOGVAR25), (claims.MEV, claims.LOGVAR50), (claims.MEV, claims.DQN)), "return", "final",
     True, "Ch. 8: above log-variance weighting and DQN, in the envs without aleatoric uncertainty"),
    ("action_and_update_rules_no_shape", reproduce.DISCRETE,
     ((r"^ens .* mev$", r"^ens .* vote$"), (claims.BAYES, claims.EMA)), "return", "final", True,
     "Ch. 8: neither the action rule nor the update rule shapes performance, across the envs"),
    ("ensembles_more_demanding", reproduce.DISCRETE, ((claims.ENS, claims.SINGLE_NETWORK),), "cost", "final", False,
     "Ch. 8: the measured wall time per env step, in each env"),
    ("updates_some_effect", reproduce.DISCRETE, ((claims.UPDATED, claims.NO_UPDATE),), "return", "final", False,
     "§7.2: some effect, in at least one env"),
    ("dqn_worse_sparse_ll", ("sparse_lunar_lander",), ((claims.DQN, claims.ENS),), "return", "final", False,
     "§7.2: DQN below the ensembles on SparseLunarLander"),
    ("sigma_can_be_suboptimal", ("two_state",), tuple((a, b) for i, a in enumerate(claims.SIGMAS)
                                                      for b in claims.SIGMAS[i + 1:]), "return", "final", False,
     "§3.1: the final returns of Figure B.5's table, at least one pair of widths apart"),
    ("zerostep_good_sparse_hopper", ("sparse_hopper",), ((claims.ZEROSTEP, claims.DDPG),), "return", "final", False,
     "performs well: not worse than DDPG by more than the margin"),
    ("ensembles_beat_pdqn_and_dqn", reproduce.DISCRETE, ((claims.ENS, claims.DQN), (claims.ENS, claims.MEV)),
     "return", "final", True, "against MV-PDQN as well as DQN, across envs"),
    ("ensembles_vary_less", reproduce.DISCRETE, ((claims.ENS, claims.DQN), (claims.ENS, claims.MEV)), "spread",
     "final", True, "less variance across seeds than both"),
    ("cartpole_converges_in_1000", ("cartpole",), ((r".", claims.CARTPOLE_SOLVED),), "return", "final", False,
     "almost all agents above the solved threshold (a quorum of configs)"),
])
def test_the_claim_is_declared_as_the_thesis_states_it(cid, envs, pairs, statistic, window, across, why):
    c = {c.id: c for c in claims.CLAIMS}[cid]
    assert (c.envs, c.pairs, c.statistic, c.window, c.across) == (envs, pairs, statistic, window, across), why
    assert c.reading or len(c.pairs) == 1, "an ambiguous sentence records its reading"


def test_both_halves_of_the_stochastic_cartpole_sentence_are_declared():
    c = {c.id: c for c in claims.CLAIMS}
    assert c["stochastic_all_comparable"].expect == "≈" and len(c["stochastic_all_comparable"].pairs) == 6
    assert c["dqn_beats_possibilistic_stochastic"].expect == ">"


# --- judging: intersections, quorum, across envs, not measurable, one Holm family ----------------------------


def test_each_means_every_part_an_average_would_hide_a_failing_one():
    """Bayes far above no update, EMA below it: their pooled mean is above, but "any update method" fails."""
    runs = [run("e", "ens c bayes mev", SHARED10 + 60 + JITTER10), run("e", "ens c ema mev", SHARED10 - 20 + JITTER10),
            run("e", "ens c none mev", SHARED10)]
    each = claim(pairs=((claims.BAYES, claims.NO_UPDATE), (claims.EMA, claims.NO_UPDATE)))
    pooled = claim(id="pooled", pairs=((claims.UPDATED, claims.NO_UPDATE),))
    results = by_id(claims.evaluate_all([each, pooled], runs))
    assert [p.verdict.verdict for p in results["t"].parts] == [judge.SUPPORTED, judge.CONTRADICTED]
    assert results["t"].verdict == judge.CONTRADICTED
    assert results["pooled"].verdict == judge.SUPPORTED


def test_a_claim_over_several_envs_holds_only_where_each_env_does():
    gaps = {"e1": 10 + JITTER10, "e2": 3 * np.sign(JITTER10 - 0.01) + JITTER10}  # e2: no consistent gain
    runs = [run(e, "A", SHARED10 + gap) for e, gap in gaps.items()] + [run(e, "B", SHARED10) for e in gaps]
    (r,) = claims.evaluate_all([claim(envs=("e1", "e2"))], runs)
    assert [p.env for p in r.parts] == ["e1", "e2"] and r.parts[0].verdict.verdict == judge.SUPPORTED
    assert r.parts[1].verdict.verdict == judge.INCONCLUSIVE and r.verdict == judge.INCONCLUSIVE


def test_a_quorum_claim_tolerates_a_few_failing_configs():
    runs = [run("cartpole", f"agent {k}", 490 + k + 4 * JITTER10) for k in range(8)]
    runs += [run("cartpole", "slow agent", 300 + 40 * JITTER10)]
    c = claim(envs=("cartpole",), pairs=((r".", 475.0),), each_config=True, quorum=0.8)
    (r,) = claims.evaluate_all([c], runs)
    assert len(r.parts) == 9 and r.verdict == judge.SUPPORTED
    (strict,) = claims.evaluate_all([dataclasses.replace(c, quorum=1.0)], runs)
    assert strict.verdict == judge.CONTRADICTED


def test_across_envs_pairs_seeds_within_each_env():
    scale = {"e1": 1.0, "e2": 100.0, "e3": -5.0}
    runs = [run(e, "A", (SHARED + 3) * s + 7) for e, s in scale.items()]
    runs += [run(e, "B", SHARED * s + 7) for e, s in scale.items()]
    (r,) = claims.evaluate_all([claim(envs=tuple(scale), across=True, pairs=(("^A", "^B"),))], runs)
    (part,) = r.parts
    assert part.env == "across envs" and part.verdict.n == 9 and part.envs == ("e1", "e2", "e3")
    # e3's scale is negative: A is below B there, so A beats B in two envs of three and the claim is not supported
    assert 0.6 < part.verdict.poi < 0.7 and r.verdict != judge.SUPPORTED


def test_an_across_env_claim_on_part_of_its_envs_names_the_envs_it_covers():
    """A 10-seed set that ran Hopper alone judges "in general" on Hopper; the report must not say all four."""
    runs = [run("e1", "A", SHARED + 3), run("e1", "B", SHARED)]
    (r,) = claims.evaluate_all([claim(envs=("e1", "e2"), across=True, pairs=(("^A", "^B"),))], runs)
    (part,) = r.parts
    assert part.envs == ("e1",) and part.verdict.n == 3
    as_json = json.loads(json.dumps(dataclasses.asdict(r), default=float))
    assert report.judged_in(as_json) == "across e1 (not run: e2)"
    assert report.judged_in({**as_json, "parts": []}) == "not run: e1, e2"


def test_an_agent_that_has_not_started_learning_is_not_measurable():
    """2 episodes of 50 steps per 1 % of budget: the early window (40 episodes, 2,000 steps) ends 200 updates in for
    a 1,000-step warm-up, but only 50 with a 1,750-step one."""
    fast = [run("e", "A", SHARED10 + 5 + JITTER10), run("e", "B", SHARED10)]
    slow = [run("e", "A", SHARED10 + 5 + JITTER10), run("e", "B", SHARED10, warmup=1750)]
    (ok,) = claims.evaluate_all([claim(window="early")], fast)
    (late,) = claims.evaluate_all([claim(window="early")], slow)
    assert ok.verdict == judge.SUPPORTED
    assert late.verdict == judge.NOT_MEASURABLE and "fewer than 100" in late.parts[0].verdict.reason


def test_one_report_is_one_holm_family():
    rng = np.random.default_rng(0)
    runs = [run("e", "A", SHARED + 1 + rng.normal(0, 0.5, 3)), run("e", "B", SHARED)]
    alone = claims.evaluate_all([claim()], runs)[0].parts[0].verdict
    three = claims.evaluate_all([claim(id=f"c{i}") for i in range(3)], runs)
    assert alone.p_adj == pytest.approx(alone.p)
    assert all(r.parts[0].verdict.p_adj == pytest.approx(min(1.0, 3 * alone.p)) for r in three)


def test_metric_statistics_average_the_rows_of_the_window():
    """Disagreement falling with env steps: over the early window it is higher than over the final one."""
    fall = lambda step: 10_000.0 / step  # noqa: E731
    r = run("e", "ens", SHARED, metrics={"disagreement": fall})
    early = claims.per_seed(r, "metric:disagreement", judge.EARLY)
    final = claims.per_seed(r, "metric:disagreement", judge.FINAL)
    assert np.allclose(early, np.mean(10_000.0 / np.arange(1000, 2001, 1000)))  # rows at steps 1,000 and 2,000
    assert np.allclose(final, np.mean(10_000.0 / np.arange(10_000, 10_001, 1000)))
    weights = {f"weight_{i}": w for i, w in enumerate(([1, 1, 1], [0.1, 0.2, 0.0], [0.0, 0.0, 0.3]))}
    nonmax = claims.per_seed(run("e", "ens", SHARED, metrics=weights), "nonmax_weight", judge.FINAL)
    assert np.allclose(nonmax, [0.05, 0.1, 0.15])


def test_rise_compares_the_final_window_with_the_one_before():
    r = run("e", "A", SHARED)
    r.returns[0][-20:] += 30.0  # seed 0 rises in its last 10 %
    assert np.allclose(claims.per_seed(r, "rise", judge.FINAL), [30.0, 0.0, 0.0])


def test_markdown_gives_each_claims_reading_parts_and_verdict():
    runs = [run("e", "A", SHARED10 + 5 + JITTER10), run("e", "B", SHARED10)]
    text = claims.markdown(claims.evaluate_all([claim(reading="read so")], runs))
    assert "Reading: read so." in text and "**supported**" in text and "| e | `^A` | `^B` | > |" in text
    assert "Holm" in text
