"""experiments/judge.py's second test: the exact sign-flip test beside the t test, verdicts that both must reach,
the zero-variance case, the minimum detectable effect and the sign-flip test's floor, on cases worked by hand."""

import itertools
import math

import numpy as np
import pytest

from possjax.experiments import judge


def brute_sign_flip(d, greater=True):
    """Every sign pattern written out: the fraction whose sum is at least (at most) the observed one."""
    d = np.asarray(d, float)
    total = d.sum()
    sums = [np.dot(s, d) for s in itertools.product((1.0, -1.0), repeat=len(d))]
    return np.mean([s >= total - 1e-12 if greater else s <= total + 1e-12 for s in sums])


# --- the sign-flip p ------------------------------------------------------------------------------------------


def test_sign_flip_p_of_three_differences_counted_by_hand():
    # d = (1, 2, −0.5), Σ d = 2.5. The 8 sign patterns give the sums 2.5, 3.5, −1.5, 0.5, −0.5, 1.5, −3.5, −2.5:
    # two are ≥ 2.5 (2.5 and 3.5), seven are ≤ 2.5 (all but 3.5), four have |sum| ≥ 2.5
    d = np.array([1.0, 2.0, -0.5])
    assert judge.sign_flip_p(d, 0.0, True) == 2 / 8
    assert judge.sign_flip_p(d, 0.0, False) == 7 / 8
    p, decides = judge.tested_hypothesis(d, ">", math.nan, judge.sign_flip_p)
    assert (p, decides) == (4 / 8, judge.SUPPORTED)  # two-sided: 2 × min(2/8, 7/8)
    # against the null mean 1: d − 1 = (0, 1, −1.5), Σ = −0.5; the zero flips to itself, so each of the sums
    # ±1 ± 1.5 (2.5, −0.5, 0.5, −2.5) comes twice, and three of the four are ≥ −0.5
    assert judge.sign_flip_p(d, 1.0, True) == 6 / 8


@pytest.mark.parametrize("n", [1, 4, 7, 9])
def test_sign_flip_p_is_the_full_enumeration(n):
    d = np.random.default_rng(n).normal(0.3, 1.0, n)
    for greater in (True, False):
        assert judge.sign_flip_p(d, 0.0, greater) == pytest.approx(brute_sign_flip(d, greater))
        assert judge.sign_flip_p(d, 0.2, greater) == pytest.approx(brute_sign_flip(d - 0.2, greater))


def test_sign_flip_floor_is_one_over_two_to_the_n():
    """All differences of one sign: only the observed pattern is as extreme (one-sided 2^−n, two-sided 2^(1−n));
    with 3 seeds 0.25 two-sided, with 10 seeds 2/1024 ≈ 0.002, above Holm's first threshold 0.05/35 ≈ 0.0014."""
    for n in (3, 10):
        d = np.linspace(1.0, 2.0, n)
        assert judge.sign_flip_p(d, 0.0, True) == 2.0 ** -n == judge.flip_floor(n, "≈")
        assert judge.tested_hypothesis(d, ">", math.nan, judge.sign_flip_p)[0] == 2.0 ** (1 - n)
        assert judge.flip_floor(n, ">") == 2.0 ** (1 - n)
    assert judge.flip_floor(10, ">") == pytest.approx(0.00195, abs=1e-5) and judge.flip_floor(10, ">") > 0.05 / 35


def test_past_the_exact_limit_the_sign_flip_p_is_a_seeded_monte_carlo():
    n = judge.SIGN_FLIP_EXACT_MAX + 5
    positive = np.linspace(1.0, 2.0, n)
    # no random pattern but the (unlikely) identity is as extreme: p = (1 + 0) / (1 + draws), the MC floor
    assert judge.sign_flip_p(positive, 0.0, True) == 1 / (1 + judge.SIGN_FLIP_DRAWS) == judge.flip_floor(n, "≈")
    mixed = np.random.default_rng(0).normal(0.2, 1.0, n)
    p = judge.sign_flip_p(mixed, 0.0, True)
    assert p == judge.sign_flip_p(mixed, 0.0, True)  # seeded: the same draws every time
    assert "Monte Carlo" in judge.paired_tests(mixed, ">", math.nan)["flip_method"]
    # against the exact value of a vector whose two halves are enumerated separately and convolved
    exact = brute_convolution(mixed)
    assert abs(p - exact) < 4 * math.sqrt(exact * (1 - exact) / judge.SIGN_FLIP_DRAWS) + 1e-5


def brute_convolution(d):
    """Exact one-sided sign-flip p of a long vector: the sums of each half enumerated, every pair compared."""
    half = len(d) // 2
    sums = [np.array([np.dot(s, part) for s in itertools.product((1.0, -1.0), repeat=len(part))])
            for part in (d[:half], d[half:])]
    total = d.sum()
    right = np.sort(sums[1])
    return sum(len(right) - np.searchsorted(right, total - left - 1e-12) for left in sums[0]) / (
        len(sums[0]) * len(right))


def test_sign_flip_bounds_hold_every_vector_within_the_slack():
    """d known only within ± slack (a table's rounding): the bounds contain the p of every d* within it."""
    rng = np.random.default_rng(3)
    d, slack = np.array([0.3, 0.1, -0.05, 0.25, 0.2, 0.15]), 0.05
    result = judge.paired_tests(d, ">", math.nan, slack=slack)
    low, high = result["p_flip_bounds"]
    assert low <= result["p_flip"] <= high and low < high
    for _ in range(200):
        exact = d + rng.uniform(-slack, slack, d.shape)
        p = judge.tested_hypothesis(exact, ">", math.nan, judge.sign_flip_p)[0]
        assert low - 1e-12 <= p <= high + 1e-12
        t = judge.tested_hypothesis(exact, ">", math.nan)[0]
        assert result["p_bounds"][0] - 1e-12 <= t <= result["p_bounds"][1] + 1e-12


# --- no variance ------------------------------------------------------------------------------------------------


def test_differences_without_variance_the_t_test_does_not_apply_and_the_sign_flip_test_is_exact():
    """Figure B.5's case: the same difference on every seed. A t statistic of ±∞ would give p = 0; the t test
    does not apply there (p = 1, a hypothesis it does not reject), and the sign-flip test gives 2 × 2^−n."""
    [v] = judge.judge([judge.compare("same", np.full(10, 1.0), np.zeros(10), "≠", margin=0.1)])
    assert v.p == 1.0 and v.verdict_t == judge.INCONCLUSIVE and "no variance" in v.note
    assert v.p_flip == 2 / 2 ** 10 and v.verdict_flip == judge.SUPPORTED  # a family of one: 0.00195 ≤ 0.05
    assert v.verdict == judge.FRAGILE and math.isnan(v.mde)
    assert judge.one_sided_p(np.full(5, 2.0), 0.0, True) == judge.one_sided_p(np.full(5, 2.0), 0.0, False) == 1.0
    [three] = judge.judge([judge.compare("same", np.full(3, 1.0), np.zeros(3), ">")])
    assert three.p_flip == 0.25 and three.verdict == judge.INCONCLUSIVE  # 3 seeds: neither test can decide


# --- both tests after Holm ---------------------------------------------------------------------------------------


def pending(name, p, p_flip, decides=judge.SUPPORTED, decides_flip=None, **fields):
    return judge.Verdict(name, ">", "", n=10, p=p, decides=decides, p_flip=p_flip,
                         decides_flip=decides_flip or decides, flip_floor=2 / 1024, **fields)


def test_a_verdict_is_decided_only_where_both_tests_agree_after_holm():
    out = judge.judge([pending("both", 0.001, 0.002), pending("t only", 0.001, 0.3),
                       pending("flip only", 0.4, 0.002), pending("neither", 0.2, 0.3),
                       pending("opposite", 0.001, 0.002, judge.SUPPORTED, judge.CONTRADICTED)])
    # each test Holm-corrected on its own (m = 5): t 0.001 × 5 = 0.005 (three of them), flip 0.002 × 5 = 0.01
    assert [(v.verdict_t, v.verdict_flip, v.verdict) for v in out] == [
        (judge.SUPPORTED, judge.SUPPORTED, judge.SUPPORTED),
        (judge.SUPPORTED, judge.INCONCLUSIVE, judge.FRAGILE),
        (judge.INCONCLUSIVE, judge.SUPPORTED, judge.FRAGILE),
        (judge.INCONCLUSIVE, judge.INCONCLUSIVE, judge.INCONCLUSIVE),
        (judge.SUPPORTED, judge.CONTRADICTED, judge.FRAGILE)]
    assert out[0].p_adj == pytest.approx(0.005) and out[0].p_flip_adj == pytest.approx(0.01)
    assert all(v.alpha_first == pytest.approx(0.01) for v in out)


def test_agreement_rule():
    S, C, I, U, F = judge.SUPPORTED, judge.CONTRADICTED, judge.INCONCLUSIVE, judge.UNSETTLED, judge.FRAGILE
    cases = {(S, S): S, (C, C): C, (I, I): I, (S, I): F, (I, C): F, (S, C): F, (S, U): F, (U, C): F, (I, U): I,
             (U, U): I, (judge.NOT_MEASURABLE, judge.NOT_MEASURABLE): judge.NOT_MEASURABLE}
    for (t, flip), expected in cases.items():
        assert judge.agreed(t, flip) == expected, (t, flip)


def test_a_claim_is_judged_under_each_test_then_combined():
    parts = judge.judge([pending("a", 0.001, 0.002), pending("b", 0.001, 0.3)])
    assert judge.claim_verdicts(parts) == (judge.SUPPORTED, judge.INCONCLUSIVE, judge.FRAGILE)
    assert judge.claim_verdicts(parts[:1]) == (judge.SUPPORTED,) * 3
    # a counterexample under one test only: contradicted by the t test, not by the sign-flip test
    mixed = judge.judge([pending("a", 0.001, 0.002), pending("c", 0.001, 0.3, judge.CONTRADICTED)])
    assert judge.claim_verdicts(mixed) == (judge.CONTRADICTED, judge.INCONCLUSIVE, judge.FRAGILE)


def test_a_p_known_only_within_bounds_is_unsettled_where_holm_could_go_either_way():
    out = judge.judge([pending("settled", 0.001, 0.002), pending("open", 0.001, math.nan, p_flip_bounds=(0.002, 1.0)),
                       pending("never", 0.5, math.nan, p_flip_bounds=(0.4, 1.0))])
    assert [v.verdict_flip for v in out] == [judge.SUPPORTED, judge.UNSETTLED, judge.INCONCLUSIVE]
    assert [v.verdict for v in out] == [judge.SUPPORTED, judge.FRAGILE, judge.INCONCLUSIVE]
    # by hand, m = 3. Lower ends 0.002, 0.002, 0.4: adjusted 0.006, 0.006, 0.4; upper ends 0.002, 1, 1: adjusted
    # 0.006, 1, 1. The settled one is rejected at both ends, the open one only at the lower.
    assert out[0].p_flip_adj == pytest.approx(0.006) and out[0].p_flip_adj_bounds == ()
    assert math.isnan(out[1].p_flip_adj) and out[1].p_flip_adj_bounds == (pytest.approx(0.006), 1.0)
    assert judge.claim_verdicts(out[:2]) == (judge.SUPPORTED, judge.UNSETTLED, judge.FRAGILE)


def test_the_sign_flip_test_cannot_reach_a_large_familys_threshold_with_ten_seeds():
    """m = 35 (Figure 7.2's 10-seed family): the smallest two-sided p of 10 seeds, 2/1024 ≈ 0.00195, is above
    0.05/35 ≈ 0.00143, so Holm's first step fails whatever the data; with m = 25 it is below 0.05/25 = 0.002."""
    d = np.linspace(5.0, 6.0, 10)  # every seed on the same side: the smallest p there is
    for m, reachable in ((35, False), (25, True)):
        out = judge.judge([judge.compare(f"c{k}", d, 0.0, ">") for k in range(m)])
        assert all(v.flip_reachable == reachable and v.p_flip == 2 / 1024 for v in out)
        assert all(v.verdict_t == judge.SUPPORTED for v in out)
        assert all(v.verdict == (judge.SUPPORTED if reachable else judge.FRAGILE) for v in out)


# --- the minimum detectable effect -------------------------------------------------------------------------------


def test_minimum_detectable_effect_on_a_known_case():
    """n = 10, s = 2, α/m = 0.05/5 = 0.01: s/√n = 0.632456; t_{0.995, 9} = 3.249836, t_{0.99, 9} = 2.821438,
    t_{0.8, 9} = 0.883404, t_{0.9, 9} = 1.383029 (tables of Student's t)."""
    se = 2 / math.sqrt(10)
    assert judge.minimum_detectable_effect(">", 10, 2.0, 0.01) == pytest.approx((3.249836 + 0.883404) * se, rel=1e-5)
    assert judge.minimum_detectable_effect(">", 10, 2.0, 0.01) == pytest.approx(2.61409, rel=1e-5)
    assert judge.minimum_detectable_effect("≥", 10, 2.0, 0.01) == pytest.approx((2.821438 + 0.883404) * se, rel=1e-5)
    assert judge.minimum_detectable_effect("≈", 10, 2.0, 0.01) == pytest.approx((2.821438 + 1.383029) * se, rel=1e-5)
    assert math.isnan(judge.minimum_detectable_effect(">", 10, 0.0, 0.01))  # no variance: the t test does not apply
    assert math.isnan(judge.minimum_detectable_effect("?", 10, 2.0, 0.01))


def test_judge_gives_each_comparison_its_mde_at_the_familys_first_threshold():
    rng = np.random.default_rng(5)
    comparisons = [judge.compare(f"c{k}", rng.normal(1.0, 2.0, 10), 0.0, ">") for k in range(5)]
    for v in judge.judge(comparisons):
        assert v.alpha_first == pytest.approx(0.01)
        assert v.mde == pytest.approx(judge.minimum_detectable_effect(">", 10, v.sd, 0.01))


# --- pairing ---------------------------------------------------------------------------------------------------------


def test_seed_correlation_is_the_mean_over_pairs_of_configs():
    up, down = np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0])
    # pairs (up, down) −1, (up, up) +1, (down, up) −1: mean −1/3; a config without variance is left out
    assert judge.seed_correlation([up, down, up.copy(), np.full(3, 7.0)]) == pytest.approx(-1 / 3)
    assert math.isnan(judge.seed_correlation([up]))
