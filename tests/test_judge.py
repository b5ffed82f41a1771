"""experiments/judge.py on synthetic per-seed results whose right verdict is known (numpy only, no training)."""

import math

import numpy as np
import pytest
from scipy import stats

from possjax.experiments import judge


def config(label, per_seed, episodes=200, episode_steps=50, warmup=1000, every=5):
    """Seeds whose every episode returns that seed's value; every episode lasts `episode_steps` env steps."""
    returns = [np.full(episodes, float(v)) for v in per_seed]
    ends = [episode_steps * np.arange(1, episodes + 1) for _ in per_seed]
    return judge.Config(label, returns, ends, warmup, every)


SHARED = np.array([0.0, 150.0, 300.0])  # the per-seed component every config shares (common random numbers)
SMALL = np.array([5.1, 4.9, 5.0])  # a small, consistent advantage


# --- paired, per seed ---


def test_paired_judge_supports_a_small_consistent_difference_that_an_unpaired_welch_test_misses():
    a, b = config("A", SHARED + SMALL), config("B", SHARED)
    [v] = judge.judge([judge.compare_groups("a_beats_b", [a], [b], judge.FINAL, ">")])
    assert v.verdict_t == judge.SUPPORTED and v.n == 3
    assert v.diff == pytest.approx(5.0) and 4.5 < v.low < v.diff < v.high < 5.5
    assert v.p < 1e-3 and v.p_adj == v.p  # a family of one
    # three seeds: the sign-flip test's smallest two-sided p is 2/2³ = 0.25, so it cannot confirm the t test
    assert v.p_flip == pytest.approx(0.25) and v.verdict_flip == judge.INCONCLUSIVE and v.verdict == judge.FRAGILE

    welch = stats.ttest_ind(SHARED + SMALL, SHARED, equal_var=False)
    assert welch.pvalue > 0.5  # the shared component swamps the difference when seeds are taken as independent


def test_a_group_pooling_four_identical_configs_is_three_seeds_not_twelve():
    pooled = [config(f"A{k}", SHARED + SMALL) for k in range(4)]
    b = [config("B", SHARED)]
    four = judge.compare_groups("pooled", pooled, b, judge.FINAL, ">")
    one = judge.compare_groups("single", pooled[:1], b, judge.FINAL, ">")
    assert four.n == one.n == 3
    assert (four.diff, four.low, four.high, four.p) == (one.diff, one.low, one.high, one.p)
    scores, reason = judge.group_scores(pooled, judge.FINAL)
    assert reason == "" and np.allclose(scores, SHARED + SMALL)


def test_a_group_is_averaged_within_each_seed_before_the_difference():
    a = [config("A1", SHARED + 2), config("A2", SHARED + 8)]  # per seed, the group's score is SHARED + 5
    v = judge.compare_groups("mean_within_seed", a, [config("B", SHARED)], judge.FINAL, ">")
    assert v.n == 3 and v.diff == pytest.approx(5.0) and v.high - v.low == pytest.approx(0.0)


def test_equivalence_uses_tost_within_the_margin():
    near = judge.compare("near", SHARED + np.array([0.1, -0.1, 0.05]), SHARED, "≈", margin=5.0)
    far = judge.compare("far", SHARED + 20 + np.array([0.1, -0.1, 0.05]), SHARED, "≈", margin=5.0)
    noisy = judge.compare("noisy", SHARED + np.array([30.0, -30.0, 1.0]), SHARED, "≈", margin=5.0)
    verdicts = {v.name: v.verdict_t for v in judge.judge([near, far, noisy])}
    assert verdicts == {"near": judge.SUPPORTED, "far": judge.CONTRADICTED, "noisy": judge.INCONCLUSIVE}
    d = np.array([0.1, -0.1, 0.05])  # TOST by hand: the larger of the two one-sided p's against ±δ
    t_low, t_high = (d.mean() + 5) / stats.sem(d), (d.mean() - 5) / stats.sem(d)
    assert near.p == pytest.approx(max(stats.t.sf(t_low, 2), stats.t.cdf(t_high, 2)))
    with pytest.raises(ValueError, match="margin"):
        judge.compare("no_margin", SHARED, SHARED, "≈")


def test_a_constant_b_is_a_one_sample_test_and_a_directionless_claim_is_only_reported():
    weights = np.array([0.01, 0.02, 0.015])
    below, shown = judge.judge([judge.compare("collapse", weights, 0.05, "<"),
                                judge.compare("shown", weights, 0.05, "?")])
    assert below.verdict_t == judge.SUPPORTED and below.mean_b == pytest.approx(0.05) and below.p_adj == below.p
    assert shown.verdict == judge.REPORTED and math.isnan(shown.p) and shown.diff == pytest.approx(-0.035)


def test_verdict_records_the_reading_and_the_numbers():
    v = judge.compare_groups("spread", [config("A", SHARED + SMALL)], [config("B", SHARED)], judge.FINAL, "<",
                             per_config=judge.levene_deviation,
                             reading="less variance: across seeds of the final-window mean (Levene deviation)")
    assert "last 10%" in v.reading and "less variance: across seeds" in v.reading
    [v] = judge.judge([v])
    assert v.n == 3 and all(math.isfinite(x) for x in (v.diff, v.low, v.high, v.p, v.p_adj))


# --- windows and warm-up ---


@pytest.mark.parametrize("window, budget, expected", [
    (judge.FINAL, 1000, (900, 1000)), (judge.FINAL, 250, (225, 250)), (judge.FINAL, 100, (80, 100)),
    (judge.FINAL, 10, (0, 10)), (judge.EARLY, 1000, (0, 200)), (judge.EARLY, 50, (0, 20)), (judge.EARLY, 10, (0, 10)),
])
def test_windows_are_fractions_of_the_budget_at_least_twenty_episodes(window, budget, expected):
    span = window.episodes(budget)
    assert (span.start, span.stop) == expected


def test_final_window_mean_is_the_last_tenth_of_each_seeds_own_budget():
    c = judge.Config("c", [np.arange(1000.0), np.arange(300.0)], [10 * np.arange(1, 1001), 10 * np.arange(1, 301)],
                     warmup_steps=100, steps_per_update=1)
    expected = [np.mean(np.arange(900, 1000)), np.mean(np.arange(270, 300))]
    assert np.allclose(judge.window_means(c, judge.FINAL), expected)


def test_a_final_window_reaching_into_the_warm_up_is_not_measurable():
    inside = config("inside", SHARED, episodes=100, episode_steps=12, every=1)  # window begins at env step 960
    after = config("after", SHARED, episodes=100, episode_steps=20, every=1)  # window begins at env step 1600
    assert "inside the warm-up" in judge.not_measurable(inside, judge.FINAL)
    assert judge.not_measurable(after, judge.FINAL) == ""
    # an early window may begin in the warm-up (episodes 0–200 of 1000 end at env step 2400, 1400 updates)...
    long = config("long", SHARED, episodes=1000, episode_steps=12, every=1)
    assert judge.not_measurable(long, judge.EARLY) == ""
    # ...but not lie wholly inside it (episodes 0–20 end at env step 240)
    assert "0 updates" in judge.not_measurable(long, judge.Window("first", 0.0, 0.02, after_warmup=False))


def test_a_group_whose_updates_start_after_the_window_is_not_measurable():
    # early window: the first 40 of 200 episodes of 50 env steps, ending at env step 2000
    learner, late = config("learner", SHARED + 50), config("late", SHARED, warmup=5000)
    v = judge.compare_groups("early", [learner], [late], judge.EARLY, ">")
    assert v.verdict == judge.NOT_MEASURABLE and "late seed 0: 0 updates" in v.reason and math.isnan(v.p)
    # the threshold: MIN_UPDATES updates by the window's end, one every 5 env steps from the warm-up on
    assert judge.not_measurable(config("c", SHARED, warmup=2000 - 5 * judge.MIN_UPDATES), judge.EARLY) == ""
    assert "99 updates" in judge.not_measurable(config("c", SHARED, warmup=2005 - 5 * judge.MIN_UPDATES), judge.EARLY)


def test_the_dqn_trap_an_agent_that_never_trained_decides_nothing_and_is_no_hypothesis():
    # 100 CartPole-like episodes of 9.9 env steps end at env step 990, before learning_starts = 1000
    never = judge.Config("DQN", [np.full(100, 10.0)] * 3, [np.linspace(9.9, 990, 100)] * 3, 1000, 5)
    ensemble = config("ens", SHARED + 100, episodes=100, episode_steps=100)
    measurable = judge.compare_groups("measurable", [config("A", SHARED + SMALL)], [config("B", SHARED)],
                                      judge.FINAL, ">")
    for window in (judge.FINAL, judge.EARLY):
        untrained = judge.compare_groups("untrained", [ensemble], [never], window, ">")
        judged = judge.judge([measurable, untrained])
        assert judged[1].verdict == judge.NOT_MEASURABLE and "DQN seed 0: 0 updates" in judged[1].reason
        assert judged[0].p_adj == judged[0].p  # the unmeasurable comparison does not count in Holm's m


# --- Holm ---


def test_holm_adjusts_a_known_set_of_p_values():
    # by hand, m = 4: sorted 0.01, 0.015, 0.02, 0.5 times 4, 3, 2, 1 = 0.04, 0.045, 0.04, 0.5; running max
    # 0.04, 0.045, 0.045, 0.5: the first three rejected at 0.05 (Bonferroni, 4p, would reject 0.01 only)
    adjusted, rejected = judge.holm([0.02, 0.5, 0.01, 0.015])
    assert np.allclose(adjusted, [0.045, 0.5, 0.04, 0.045])
    assert rejected.tolist() == [True, False, True, True]
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    adjusted, rejected = judge.holm([0.01, 0.04, 0.03, 0.005])
    assert np.allclose(adjusted, [0.03, 0.06, 0.06, 0.02]) and rejected.tolist() == [True, False, False, True]
    adjusted, rejected = judge.holm([0.03, math.nan, 0.04])  # NaN: no hypothesis, m = 2
    assert np.allclose(adjusted[[0, 2]], [0.06, 0.06]) and math.isnan(adjusted[1]) and not rejected.any()
    assert np.allclose(judge.holm([0.3, 0.9])[0], [0.6, 0.9]) and judge.holm([0.8, 0.7])[0].max() == 1.0


def two_tests(name, expect, p, decides, **fields):
    """A pending comparison whose two tests give the same p and decide the same way."""
    return judge.Verdict(name, expect, "", p=p, decides=decides, p_flip=p, decides_flip=decides, **fields)


def test_judge_applies_holm_across_the_report_and_keeps_each_tests_direction():
    pending = [two_tests("a", ">", 0.02, judge.SUPPORTED), two_tests("b", ">", 0.5, judge.SUPPORTED),
               two_tests("c", "<", 0.01, judge.CONTRADICTED), two_tests("d", "≈", 0.015, judge.SUPPORTED),
               judge.Verdict("e", ">", "", verdict=judge.NOT_MEASURABLE)]
    out = judge.judge(pending)
    assert [v.verdict for v in out] == [judge.SUPPORTED, judge.INCONCLUSIVE, judge.CONTRADICTED, judge.SUPPORTED,
                                        judge.NOT_MEASURABLE]
    assert np.allclose([v.p_adj for v in out[:4]], [0.045, 0.5, 0.04, 0.045]) and math.isnan(out[4].p_adj)
    alone = judge.judge([two_tests("x", ">", 0.03, judge.SUPPORTED)])[0]
    in_family = judge.judge([two_tests(k, ">", 0.03, judge.SUPPORTED) for k in "xyz"])
    assert alone.verdict == judge.SUPPORTED  # significant alone...
    assert [v.verdict for v in in_family] == [judge.INCONCLUSIVE] * 3  # ...not as one of three: 3 × 0.03 > 0.05
    in_family = judge.judge([two_tests(k, ">", p, judge.SUPPORTED) for k, p in zip("xyz", (0.01, 0.04, 0.2))])
    assert [v.verdict for v in in_family] == [judge.SUPPORTED, judge.INCONCLUSIVE, judge.INCONCLUSIVE]


# --- intersection claims ---


def test_one_failing_pair_makes_an_each_claim_not_supported():
    none = config("none", SHARED)
    bayes, ema = config("bayes", SHARED + SMALL), config("ema", SHARED + np.array([3.0, -3.0, 0.5]))
    parts = judge.judge([judge.compare_groups(f"{u}_beats_none", [c], [none], judge.FINAL, ">")
                         for u, c in (("bayes", bayes), ("ema", ema))])
    assert [v.verdict_t for v in parts] == [judge.SUPPORTED, judge.INCONCLUSIVE]
    assert judge.claim_verdicts(parts)[0] == judge.INCONCLUSIVE
    assert judge.claim_verdicts(parts[:1])[0] == judge.SUPPORTED


@pytest.mark.parametrize("verdicts, expected", [
    ((judge.SUPPORTED, judge.SUPPORTED), judge.SUPPORTED),
    ((judge.SUPPORTED, judge.INCONCLUSIVE), judge.INCONCLUSIVE),
    ((judge.SUPPORTED, judge.CONTRADICTED), judge.CONTRADICTED),
    ((judge.SUPPORTED, judge.NOT_MEASURABLE), judge.NOT_MEASURABLE),
    ((judge.NOT_MEASURABLE, judge.CONTRADICTED), judge.CONTRADICTED),
    ((judge.INCONCLUSIVE, judge.NOT_MEASURABLE), judge.NOT_MEASURABLE),
])
def test_intersection_rule(verdicts, expected):
    parts = [judge.Verdict(f"p{k}", ">", "", verdict=v) for k, v in enumerate(verdicts)]
    assert judge.all_of("claim", parts).verdict == expected


def test_intersection_needs_judged_parts():
    with pytest.raises(ValueError, match="judge"):
        judge.all_of("claim", [judge.Verdict("p", ">", "")])


# --- across environments ---

SCALES = {"cartpole": (0.0, 500.0), "lunar_lander": (-300.0, 200.0), "hopper": (0.0, 3000.0), "sparse": (-10.0, 0.0)}


def env_scores(advantage):
    """Per env, per-seed scores of A and B: a shared per-seed part, A ahead by `advantage[env]` of the env's range."""
    rng = np.random.default_rng(1)
    a, b = {}, {}
    for env, (low, high) in SCALES.items():
        span = high - low
        b[env] = low + span * (0.3 + 0.2 * rng.random(3))
        a[env] = b[env] + span * advantage[env] * (1 + 0.1 * rng.standard_normal(3))
    return a, b


def brute_iqm(x):
    x = np.sort(np.ravel(x))
    k = len(x) // 4
    return x[k:len(x) - k].mean()


@pytest.mark.parametrize("n", [3, 7, 10, 12, 13])
def test_iqm_is_the_mean_of_the_middle_half(n):
    x = np.random.default_rng(n).normal(size=n)
    assert judge.iqm(x) == pytest.approx(brute_iqm(x))


def test_normalisation_maps_each_env_onto_its_reference_range():
    ranges = judge.reference_ranges({"e": [np.array([2.0, 4.0]), np.array([3.0, 6.0])]})
    assert ranges == {"e": (2.0, 6.0)}
    assert np.allclose(judge.normalise(np.array([2.0, 4.0, 6.0]), ranges["e"]), [0.0, 0.5, 1.0])
    assert np.allclose(judge.normalise(np.array([-1.0, 3.0]), (-1.0, 3.0)), [0.0, 1.0])  # a caller's random / best
    assert np.allclose(judge.normalise(np.array([5.0, 5.0]), (5.0, 5.0)), 0.0)


def test_across_envs_one_algorithm_better_in_every_env_is_supported():
    a, b = env_scores({env: 0.1 for env in SCALES})
    [v] = judge.judge([judge.across_envs("in_general", a, b, ">")])
    assert v.verdict == judge.SUPPORTED and v.n == 12
    assert v.p <= 2 / 2 ** 12 + 1e-12  # exact randomisation: only the identity and the full swap are as extreme
    assert v.poi == 1.0 and v.poi_low == 1.0 and 0 < v.low <= v.diff <= v.high
    ranges = judge.reference_ranges({env: (a[env], b[env]) for env in SCALES})
    norm_a = np.concatenate([judge.normalise(a[e], ranges[e]) for e in SCALES])
    norm_b = np.concatenate([judge.normalise(b[e], ranges[e]) for e in SCALES])
    assert v.mean_a == pytest.approx(brute_iqm(norm_a)) and v.mean_b == pytest.approx(brute_iqm(norm_b))
    [worse] = judge.judge([judge.across_envs("in_general", a, b, "<")])
    assert worse.verdict == judge.CONTRADICTED


def test_across_envs_mixed_is_inconclusive():
    a, b = env_scores({"cartpole": 0.1, "lunar_lander": -0.1, "hopper": 0.1, "sparse": -0.1})
    [v] = judge.judge([judge.across_envs("in_general", a, b, ">")])
    assert v.verdict == judge.INCONCLUSIVE and v.p > 0.05 and v.low < 0 < v.high
    assert v.poi == pytest.approx(0.5)


def test_across_envs_from_configs_keeps_seeds_paired_and_needs_every_env_measurable():
    a, b = env_scores({env: 0.1 for env in SCALES})
    groups_a = {env: [config(f"A {env}", a[env])] for env in SCALES}
    groups_b = {env: [config(f"B {env}", b[env])] for env in SCALES}
    [v] = judge.judge([judge.compare_groups_across_envs("in_general", groups_a, groups_b, judge.FINAL, ">")])
    assert v.verdict == judge.SUPPORTED and "across 4 envs" in v.reading
    groups_b["hopper"] = [config("B hopper", b["hopper"], warmup=20_000)]
    v = judge.compare_groups_across_envs("in_general", groups_a, groups_b, judge.FINAL, ">")
    assert v.verdict == judge.NOT_MEASURABLE and v.reason.startswith("hopper: B hopper")


# --- non-inferiority, "almost all", "≈" across envs ---


def test_non_inferiority_supports_better_or_slightly_worse_and_contradicts_much_worse():
    jitter = np.array([0.2, -0.2, 0.1])
    cases = {"better": SHARED + 20 + jitter, "slightly worse": SHARED - 1 + jitter, "much worse": SHARED - 30 + jitter}
    verdicts = {v.name: v.verdict_t for v in judge.judge([judge.compare(k, a, SHARED, "≥", margin=5.0)
                                                          for k, a in cases.items()])}
    assert verdicts == {"better": judge.SUPPORTED, "slightly worse": judge.SUPPORTED, "much worse": judge.CONTRADICTED}


@pytest.mark.parametrize("verdicts, expected", [
    ([judge.SUPPORTED] * 8 + [judge.CONTRADICTED] * 2, judge.SUPPORTED),  # 8 of 10 reach a quorum of 80 %
    ([judge.SUPPORTED] * 7 + [judge.CONTRADICTED] * 3, judge.CONTRADICTED),  # 3 counterexamples: 80 % unreachable
    ([judge.SUPPORTED] * 7 + [judge.INCONCLUSIVE] * 3, judge.INCONCLUSIVE),
    ([judge.SUPPORTED] * 7 + [judge.NOT_MEASURABLE] * 3, judge.NOT_MEASURABLE),
])
def test_almost_all_is_a_quorum(verdicts, expected):
    parts = [judge.Verdict(f"p{i}", ">", "", verdict=v) for i, v in enumerate(verdicts)]
    assert judge.most_of("almost all", parts, 0.8).verdict == expected


def test_across_envs_equivalence_is_a_tost_on_the_normalised_differences():
    _, base = env_scores({e: 0.0 for e in SCALES})
    rng = np.random.default_rng(1)
    near = {e: x + 0.01 * (SCALES[e][1] - SCALES[e][0]) * rng.normal(size=x.shape) for e, x in base.items()}
    far = {e: x + 0.3 * (SCALES[e][1] - SCALES[e][0]) for e, x in base.items()}
    ref = {e: SCALES[e] for e in SCALES}
    verdicts = judge.judge([judge.across_envs("near", near, base, "≈", ref),
                            judge.across_envs("far", far, base, "≈", ref)])
    assert [v.verdict for v in verdicts] == [judge.SUPPORTED, judge.FRAGILE]
    assert verdicts[0].margin == judge.ACROSS_MARGIN
    # "far" moves every pair by the same 0.3 of its range: no variance, the t test does not apply, the sign-flip
    # test contradicts exactly (p of the two-sided test of ±δ: 2 × 2^−12)
    assert verdicts[1].verdict_t == judge.INCONCLUSIVE and verdicts[1].p == 1.0 and "no variance" in verdicts[1].note
    assert verdicts[1].verdict_flip == judge.CONTRADICTED and verdicts[1].p_flip == pytest.approx(2 / 2 ** 12)


def test_across_envs_equivalence_reports_the_statistic_it_tests():
    """"≈" across envs tests the mean of the paired normalised differences: its difference and interval are those
    of that mean (a t interval), not the IQM's bootstrap interval."""
    _, base = env_scores({e: 0.0 for e in SCALES})
    rng = np.random.default_rng(2)
    other = {e: x + 0.05 * (SCALES[e][1] - SCALES[e][0]) * rng.normal(size=x.shape) for e, x in base.items()}
    ref = {e: SCALES[e] for e in SCALES}
    v = judge.across_envs("eq", other, base, "≈", ref)
    d = np.concatenate([judge.normalise(other[e], ref[e]) - judge.normalise(base[e], ref[e]) for e in SCALES])
    half = stats.t.ppf(0.975, len(d) - 1) * np.std(d, ddof=1) / np.sqrt(len(d))
    np.testing.assert_allclose([v.diff, v.low, v.high], [d.mean(), d.mean() - half, d.mean() + half], rtol=1e-9)
    assert "mean of the paired differences" in v.reading
