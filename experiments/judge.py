"""A statistical judge of comparative claims, from the per-seed results of reproduction runs.

How a claim is judged, one idea per function:

* Seeds are the samples, paired across configs. Every config runs seeds 0..S−1 from the same base seed, so
  seed i of one config shares its environment and exploration stream with seed i of every other. A group that
  pools several configs is averaged within each seed first (`group_scores`), and "A > B" is judged on the
  per-seed differences d_i = A_i − B_i (`compare`): S seeds are S samples however many configs a group pools.
  Pairing removes variance only where A_i and B_i are correlated across seeds; `seed_correlation` measures it.
* A window is a stretch of each seed's episode budget (`Window`, `FINAL`, `EARLY`). A group whose agents have
  made fewer than `MIN_UPDATES` updates by the window's end, or whose final window reaches into the warm-up, is
  "not measurable" there (`not_measurable`).
* Two tests judge every comparison (`paired_tests`): the one-sample t test on the differences (`one_sided_p`) and
  the exact paired permutation test that flips the sign of each difference (`sign_flip_p`; all 2^n patterns up to
  n = `SIGN_FLIP_EXACT_MAX`, else `SIGN_FLIP_DRAWS` seeded Monte Carlo patterns). Equivalence ("≈") is two
  one-sided tests (TOST) on the differences shifted by ±δ, in both tests alike (`decide`).
* All comparisons of one report are one family, corrected by Holm's step-down procedure at `ALPHA`, each test on
  its own (`holm`, `judge`). A comparison is decided only where both tests reject and decide the same way; where
  one test decides and the other does not, it is "fragile" (`agreed`).
* Each comparison carries its minimum detectable effect (`minimum_detectable_effect`): what its seeds could have
  detected at the family's strictest Holm threshold α/m with `POWER`, so that "inconclusive" says how large an
  effect could hide; and whether the sign-flip test could reject it at all in its family (`Verdict.flip_reachable`).
* A sentence about each of several cases holds only where each of its comparisons does (`all_of`,
  `claim_verdicts`).
* A sentence about all tasks at once compares interquartile means of per-env normalised scores, in the manner of
  Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice" (`across_envs`).

Verdicts: "supported", "contradicted", "inconclusive", "fragile", "not measurable", and "reported" for a
difference whose direction the thesis does not state (numbers only, outside the Holm family).

Pure numpy/scipy. The rliable package has the same IQM (scipy's 25 % trimmed mean), but it pulls in arch and
statsmodels (and its bootstrap module fails to import with arch 7.2 and pandas 3), and its probability of
improvement (Mann–Whitney over all pairs of runs) and per-algorithm bootstrap treat the two groups' seeds as
independent; here seeds stay paired, so the few lines are written out.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np
from scipy import stats

ALPHA = 0.05  # family-wise error rate of one report's verdicts
# Updates an agent must have made by the end of a window before its returns there say anything about learning.
# 100 DQN updates (train_every 5: 500 env steps past the warm-up) are five time constants of the soft target
# update (τ = 0.05: 1 − 0.95¹⁰⁰ > 99 % of the target network replaced) and sample each transition of a
# 1,000-step warm-up buffer about 25 times at batch 256; with fewer, a window shows the untrained network.
MIN_UPDATES = 100
MIN_WINDOW_EPISODES = 20  # below this a window's mean is one or two noisy episodes per seed
BOOTSTRAP_REPS = 10_000  # enough resamples for stable 2.5 % / 97.5 % percentiles
# Permutation tests (sign flips of paired differences, label swaps of pairs): every one of the 2^n patterns up to
# n = 20 pairs (about a million), beyond that this many seeded random patterns, p = (1 + hits) / (1 + draws): the
# Monte Carlo error of a p near 0.001 is then about 0.0001.
SIGN_FLIP_EXACT_MAX = 20
SIGN_FLIP_DRAWS = 100_000
POWER = 0.8  # of the minimum detectable effect

SUPPORTED, CONTRADICTED, INCONCLUSIVE = "supported", "contradicted", "inconclusive"
NOT_MEASURABLE, REPORTED, PENDING = "not measurable", "reported", "pending"
FRAGILE = "fragile"  # one test decides, the other does not (or decides the other way)
UNSETTLED = "unsettled"  # one test's outcome, where its p is known only within bounds that straddle the threshold
DECIDED = (SUPPORTED, CONTRADICTED)


# --- Runs and windows ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Config:
    """One config's runs in one env: per seed, its episode returns and the env step at which each episode ended,
    and when its agent updates (`possjax.train.Schedule`: after `warmup_steps` env steps, one update every
    `steps_per_update` = algo.train_every env steps)."""

    label: str
    returns: Sequence[np.ndarray]  # per seed, the counted episodes' returns in order
    end_steps: Sequence[np.ndarray]  # per seed, the env step at which each of those episodes ended
    warmup_steps: int
    steps_per_update: int

    @property
    def num_seeds(self) -> int:
        return len(self.returns)

    def updates_by(self, step: float) -> int:
        """Updates made in the env steps before `step`."""
        return max(0, math.ceil((step - self.warmup_steps) / self.steps_per_update))


@dataclasses.dataclass(frozen=True)
class Window:
    """A stretch [start, stop) of each seed's episode budget, as fractions of it, at least MIN_WINDOW_EPISODES
    long: a window that ends with the budget is widened towards its start, any other towards its end (never past
    the budget). `after_warmup`: every episode in it must begin after the warm-up, else it is not measurable."""

    name: str
    start: float
    stop: float
    after_warmup: bool

    def episodes(self, budget: int) -> slice:
        """The window's episodes in a budget of `budget` episodes."""
        width = max(MIN_WINDOW_EPISODES, math.ceil(round((self.stop - self.start) * budget, 9)))
        if self.stop >= 1:
            return slice(max(0, budget - width), budget)
        first = math.floor(round(self.start * budget, 9))
        return slice(first, min(budget, first + width))

    def describe(self) -> str:
        where = f"last {1 - self.start:.0%}" if self.stop >= 1 else f"episodes {self.start:.0%}–{self.stop:.0%}"
        return (f"{self.name}: mean return over the {where} of each seed's budget (≥ {MIN_WINDOW_EPISODES} episodes)"
                + (", none inside the warm-up" if self.after_warmup else ", warm-up included")
                + f"; ≥ {MIN_UPDATES} updates by its end")


# The asymptote: the last 10 % of the budget, after the warm-up.
FINAL = Window("final", 0.9, 1.0, after_warmup=True)
# Speed of learning: the first 20 % of the budget, warm-up included (each config's warm-up is the same number of
# env steps, so it dilutes both groups alike); only once every agent has made MIN_UPDATES updates by its end.
EARLY = Window("early", 0.0, 0.2, after_warmup=False)


def not_measurable(config: Config, window: Window) -> str:
    """Why `config` cannot be judged in `window`, or "" if it can: a seed with no episode there, a seed whose agent
    has made fewer than MIN_UPDATES updates by the window's end, or (after_warmup) whose window begins inside
    the warm-up."""
    for seed, (returns, ends) in enumerate(zip(config.returns, config.end_steps)):
        span = window.episodes(len(returns))
        if span.stop <= span.start:
            return f"{config.label} seed {seed}: no episode in the {window.name} window"
        end = float(ends[span.stop - 1])
        begin = float(ends[span.start - 1]) if span.start > 0 else 0.0
        updates = config.updates_by(end)
        if updates < MIN_UPDATES:
            return (f"{config.label} seed {seed}: {updates} updates by the end of the {window.name} window "
                    f"(env step {end:.0f}, warm-up {config.warmup_steps}), fewer than {MIN_UPDATES}")
        if window.after_warmup and begin < config.warmup_steps:
            return (f"{config.label} seed {seed}: the {window.name} window begins at env step {begin:.0f}, inside "
                    f"the warm-up of {config.warmup_steps} env steps")
    return ""


def window_means(config: Config, window: Window) -> np.ndarray:
    """Per seed: the mean return over the window's episodes of that seed's budget."""
    return np.array([np.mean(r[window.episodes(len(r))]) if len(r) else np.nan for r in config.returns])


def levene_deviation(per_seed: np.ndarray) -> np.ndarray:
    """Per seed: |x_i − mean x|, whose mean over seeds is Levene's measure of the spread across seeds."""
    return np.abs(per_seed - np.nanmean(per_seed))


def group_scores(configs: Sequence[Config], window: Window,
                 per_config: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[np.ndarray, str]:
    """Per seed: the mean over the group's configs of their window means (each first mapped by `per_config`, e.g.
    `levene_deviation`), and why the group is not measurable there ("" if it is).

    Averaging within a seed keeps seed i one sample however many configs the group pools: under common random
    numbers seed i of each config is not an independent draw."""
    if not configs:
        raise ValueError("a group needs at least one config")
    if len({c.num_seeds for c in configs}) != 1:
        raise ValueError(f"the group's configs have different seed counts: {[c.num_seeds for c in configs]}")
    per = np.array([(per_config or (lambda x: x))(window_means(c, window)) for c in configs])
    reasons = [r for r in (not_measurable(c, window) for c in configs) if r]
    return per.mean(axis=0), "; ".join(reasons)


# --- One paired comparison ----------------------------------------------------------------------------------


class Bounded(NamedTuple):
    """A p-value known to lie in [low, high]; p is its value on the data as given (low == p == high: exact)."""

    low: float
    p: float
    high: float

    @staticmethod
    def exact(p: float) -> "Bounded":
        return Bounded(p, p, p)

    def map(self, f: Callable[..., float], *others: "Bounded") -> "Bounded":
        """`f` applied bound by bound (f must be non-decreasing in each argument)."""
        return Bounded(*(f(*values) for values in zip(self, *others)))


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One comparison: the reading taken, the numbers behind it, both tests and (after `judge`) its verdict.

    diff, low, high: mean of the per-seed differences A_i − B_i and its 95 % t interval (unadjusted); across envs,
    IQM(A) − IQM(B) and its stratified-bootstrap 95 % interval ("≈": the mean of the paired normalised differences
    and its t interval, what its TOST tests). mean_d, sd: mean and sample SD of the differences the tests see
    (across envs: of the paired normalised differences). p: the raw p of the t test whose rejection would conclude
    `decides`; p_flip: that of the sign-flip test (across envs, for "<" / ">": the label-swap test of the IQM
    difference), concluding `decides_flip`; p_adj, p_flip_adj: each after Holm's correction over the report, each
    test its own family. *_bounds: (low, high) where a p is known only within bounds (a report re-judged from
    rounded per-seed values), else ()."""

    name: str
    expect: str  # ">", "<", "≈", "≠", "≥" (A not below B by more than the margin), "?"
    reading: str  # how the sentence is read where it is ambiguous: window, statistic, margin, pooling
    verdict: str = PENDING  # both tests together (`agreed`)
    reason: str = ""  # why not measurable (or, inconclusive before any test, why untestable)
    n: int = 0  # paired seeds (across envs: env × seed pairs)
    mean_a: float = math.nan  # across envs: IQM of A's normalised scores
    mean_b: float = math.nan
    diff: float = math.nan
    low: float = math.nan
    high: float = math.nan
    margin: float = math.nan  # δ of "≈" / "≠" / "≥"
    p: float = math.nan  # the t test
    p_adj: float = math.nan
    decides: str = ""  # SUPPORTED or CONTRADICTED: what rejecting the t test's hypothesis concludes
    poi: float = math.nan  # across envs: paired probability of improvement P(A > B), with its bootstrap interval
    poi_low: float = math.nan
    poi_high: float = math.nan
    mean_d: float = math.nan
    sd: float = math.nan
    p_flip: float = math.nan  # the sign-flip test
    p_flip_adj: float = math.nan
    decides_flip: str = ""
    verdict_t: str = ""  # each test's own verdict after its Holm correction (UNSETTLED where bounds straddle)
    verdict_flip: str = ""
    p_bounds: tuple = ()
    p_flip_bounds: tuple = ()
    p_adj_bounds: tuple = ()
    p_flip_adj_bounds: tuple = ()
    flip_method: str = ""  # how the sign-flip p was computed (exact enumeration or Monte Carlo)
    flip_floor: float = math.nan  # the smallest p the sign-flip test can give with these n pairs
    flip_reachable: bool = True  # whether the sign-flip test could reject this comparison in its family at all
    alpha_first: float = math.nan  # Holm's strictest threshold in the family, α/m
    mde: float = math.nan  # minimum detectable effect of the t test at alpha_first with POWER
    note: str = ""  # e.g. the t test not applying to differences without variance
    scores_a: tuple = ()  # per seed (across envs: per env × seed pair, normalised), the values compared
    scores_b: tuple = ()
    strata: tuple = ()  # across envs: pairs per env, in the order of scores_a


def _is_constant(d: np.ndarray) -> bool:
    """No variance: every difference the same (up to float rounding of the mean)."""
    return len(d) < 2 or float(np.std(d)) <= 1e-12 * max(1.0, float(np.max(np.abs(d))))


def _t_p(n: int, mean: float, sd: float, null: float, greater: bool) -> float:
    if n < 2 or not sd > 0:
        return 1.0  # no variance: the t test does not apply and rejects nothing
    t = (mean - null) / (sd / math.sqrt(n))
    return float(stats.t.sf(t, n - 1) if greater else stats.t.cdf(t, n - 1))


def one_sided_p(d: np.ndarray, null: float, greater: bool) -> float:
    """p of the one-sample t test of H0: mean(d) ≤ null against mean(d) > null (greater), or the mirror.

    Differences without variance (every d_i the same) give no t statistic (0/0 in its scale): the t test does not
    apply there and its p is 1, not the 0 that an infinite t would give; the sign-flip test decides such data
    exactly (`sign_flip_p`)."""
    d = np.asarray(d, float)
    if _is_constant(d):
        return 1.0
    return _t_p(len(d), float(np.mean(d)), float(np.std(d, ddof=1)), null, greater)


def t_test_bounds(n: int, mean: float, sd: float, null: float, greater: bool, mean_slack: float = 0.0,
                  sd_slack: float = 0.0) -> Bounded:
    """`one_sided_p` from the differences' n, mean and sample SD, each known within ± its slack: the p is monotone
    in the mean and (for a mean on one side of the null) in the SD, so its bounds are at the corners."""
    point = _t_p(n, mean, sd, null, greater)
    if not (mean_slack or sd_slack):
        return Bounded.exact(point)
    corners = [_t_p(n, m, s, null, greater) for m in (mean - mean_slack, mean + mean_slack)
               for s in (sd - sd_slack, sd + sd_slack) if s > 0]
    if sd - sd_slack <= 0:  # an SD near 0 can make t as large as it likes, of either sign
        corners += [0.0, 1.0]
    return Bounded(min(corners + [point]), point, max(corners + [point]))


def _flip_counts(e: np.ndarray, slack: np.ndarray, greater: bool, seed: int) -> Bounded:
    """One-sided sign-flip p of Σ e_i against its sign-flip distribution, each e_i known within ± slack_i.

    Flipping the set F of signs moves the sum by −2 Σ_F e_i, so a pattern is as extreme as the data (greater)
    exactly when Σ_F e_i ≤ 0: counted for sure where Σ_F e_i + Σ_F slack_i ≤ 0, possibly where
    Σ_F e_i − Σ_F slack_i ≤ 0."""
    x = np.asarray(e, float) * (1.0 if greater else -1.0)
    slack = np.zeros_like(x) if slack is None else np.broadcast_to(np.asarray(slack, float), x.shape)
    tol = 1e-9 * max(1.0, float(np.sum(np.abs(x))))  # float rounding of sums that are 0
    if len(x) <= SIGN_FLIP_EXACT_MAX:
        sums, slacks = np.zeros(1), np.zeros(1)
        for xi, si in zip(x, slack):  # every subset F, built one element at a time (F = ∅ first)
            sums, slacks = np.concatenate([sums, sums + xi]), np.concatenate([slacks, slacks + si])
        total = len(sums)
        return Bounded(*(np.count_nonzero(v <= tol) / total for v in (sums + slacks, sums, sums - slacks)))
    rng, hits = np.random.default_rng(seed), np.zeros(3)
    for start in range(0, SIGN_FLIP_DRAWS, 10_000):
        flipped = (rng.random((min(10_000, SIGN_FLIP_DRAWS - start), len(x))) < 0.5).astype(float)
        sums, slacks = flipped @ x, flipped @ slack
        hits += [np.count_nonzero(v <= tol) for v in (sums + slacks, sums, sums - slacks)]
    return Bounded(*((1 + h) / (1 + SIGN_FLIP_DRAWS) for h in hits))


def sign_flip_p(d: np.ndarray, null: float = 0.0, greater: bool = True, seed: int = 0) -> float:
    """p of the paired permutation (sign-flip) test of H0: the differences d_i − null are symmetric about 0,
    against a mean above `null` (greater) or below it: the fraction of the 2^n sign patterns s whose
    Σ s_i (d_i − null) is at least (at most) the observed Σ (d_i − null), the observed pattern included; exact up
    to SIGN_FLIP_EXACT_MAX differences, else SIGN_FLIP_DRAWS seeded Monte Carlo patterns.

    With n differences its smallest one-sided p is 2^−n (all of one sign): 1/8 with 3 seeds, 1/1024 with 10.
    Differences without variance are decided exactly: 2^−n where they all lie on the tested side of the null."""
    return _flip_counts(np.asarray(d, float) - null, None, greater, seed).p


def flip_floor(n: int, expect: str, label_swaps: bool = False) -> float:
    """The smallest p the sign-flip test of `expect` can give with n pairs: 2^−n one-sided ("≈", "≥", "≠" whose
    TOST decides against), 2^(1−n) two-sided ("<", ">"; the label-swap test of an IQM difference alike)."""
    if n > SIGN_FLIP_EXACT_MAX:
        one = 1 / (1 + SIGN_FLIP_DRAWS)
    else:
        one = 2.0 ** -n
    return min(1.0, 2 * one) if expect in ("<", ">") or label_swaps else one


def decide(expect: str, margin: float, mean: float, one_sided: Callable[[float, bool], Bounded]) -> tuple[Bounded, str]:
    """The p of the one test whose rejection would decide the claim, and what it would decide; `one_sided(null,
    greater)` is the test's one-sided p against the null mean(d) = null (the t test or the sign-flip test).

    ">" / "<": the two-sided test of mean(d) = 0 (2 × the smaller one-sided p), decided by the sign of mean(d):
      supported on the claimed side, contradicted on the other, each wrong at most α.
    "≈": TOST, equivalence within ±margin (the larger of the two one-sided p's against −δ and +δ), supports; the
      two-sided test that mean(d) lies outside ±δ contradicts. At most one of the two is below ½, and only the
      one whose hypothesis is false can err, so the smaller p is the test.
    "≠": the two-sided test of 0 supports, TOST contradicts.
    "≥" (non-inferiority, "performs well" against a baseline): the one-sided test of mean(d) ≤ −δ supports, the
      one-sided test of mean(d) ≥ −δ contradicts; the smaller of the two p's is the test."""
    def two_sided(x: Bounded, y: Bounded) -> Bounded:
        return x.map(lambda u, v: min(1.0, 2 * min(u, v)), y)

    if expect in ("<", ">"):
        if mean == 0:
            return Bounded.exact(1.0), ""
        return two_sided(one_sided(0.0, True), one_sided(0.0, False)), (
            SUPPORTED if (mean > 0) == (expect == ">") else CONTRADICTED)
    if not margin > 0:
        raise ValueError(f"{expect!r} needs a margin δ > 0")
    tost = one_sided(-margin, True).map(max, one_sided(margin, False))
    if expect == "≈":
        outside = two_sided(one_sided(margin, True), one_sided(-margin, False))
        return (tost, SUPPORTED) if tost.p <= outside.p else (outside, CONTRADICTED)
    if expect == "≠":
        zero = two_sided(one_sided(0.0, True), one_sided(0.0, False))
        return (zero, SUPPORTED) if zero.p <= tost.p else (tost, CONTRADICTED)
    if expect == "≥":
        above, below = one_sided(-margin, True), one_sided(-margin, False)
        return (above, SUPPORTED) if above.p <= below.p else (below, CONTRADICTED)
    raise ValueError(f"unknown direction {expect!r}")


def tested_hypothesis(d: np.ndarray, expect: str, margin: float,
                      one_sided: Callable[[np.ndarray, float, bool], float] = one_sided_p) -> tuple[float, str]:
    """`decide` with the t test (or another one-sided test of the same signature, e.g. `sign_flip_p`) on d."""
    p, decides = decide(expect, margin, float(np.mean(d)), lambda null, greater: Bounded.exact(
        one_sided(d, null, greater)))
    return p.p, decides


def _bounds(b: Bounded) -> tuple:
    return () if b.high - b.low <= 1e-15 else (float(b.low), float(b.high))


ZERO_VARIANCE = "the differences have no variance: the t test does not apply (p = 1), the sign-flip test is exact"


def paired_tests(d: np.ndarray, expect: str, margin: float, slack: np.ndarray | float | None = None,
                 t_summary: tuple[int, float, float] | None = None, seed: int = 0) -> dict:
    """Both tests of one comparison on its differences d, as Verdict fields: the t test (`p`, `decides`) and the
    sign-flip test (`p_flip`, `decides_flip`), with `flip_method`, `flip_floor` and a `note`.

    `slack`: each d_i known only within ± slack_i (e.g. re-read from a table that rounds them): both p's then have
    bounds, the t test's from the mean known within ± mean(slack) and the SD within ± ‖slack‖ / √(n − 1).
    `t_summary`: (n, mean, sample SD) of the exact differences where d itself is only known within its slack: the
    t test is then exact, from those."""
    d = np.asarray(d, float)
    n, mean, sd = t_summary if t_summary is not None else (len(d), float(np.mean(d)), float(np.std(d, ddof=1)))
    constant = not sd > 1e-12 * max(1.0, abs(mean)) if t_summary is not None else _is_constant(d)
    mean_slack = sd_slack = 0.0
    if slack is not None and t_summary is None and len(d) > 1:
        s = np.broadcast_to(np.asarray(slack, float), d.shape)
        mean_slack, sd_slack = float(np.mean(s)), float(np.linalg.norm(s)) / math.sqrt(len(d) - 1)
    p_t, decides = decide(expect, margin, mean, lambda null, greater: (
        Bounded.exact(1.0) if constant and not sd_slack else
        t_test_bounds(n, mean, sd, null, greater, mean_slack, sd_slack)))
    p_f, decides_flip = decide(expect, margin, float(np.mean(d)),
                               lambda null, greater: _flip_counts(d - null, slack, greater, seed))
    method = (f"exact: all 2^{len(d)} sign flips" if len(d) <= SIGN_FLIP_EXACT_MAX
              else f"Monte Carlo: {SIGN_FLIP_DRAWS:,} random sign flips (seed {seed})")
    return dict(p=p_t.p, decides=decides, p_bounds=_bounds(p_t), p_flip=p_f.p, decides_flip=decides_flip,
                p_flip_bounds=_bounds(p_f), flip_method=method, flip_floor=flip_floor(len(d), expect),
                note=ZERO_VARIANCE if constant and not sd_slack else "")


def paired(a: np.ndarray, b: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """A's and B's scores on the seeds where both are finite (b a constant: repeated for every seed)."""
    a = np.asarray(a, float)
    b = np.broadcast_to(np.asarray(b, float), a.shape)
    keep = np.isfinite(a) & np.isfinite(b)
    return a[keep], b[keep]


def relative_margin(a: np.ndarray, b: np.ndarray | float, fraction: float = 0.1) -> float:
    """δ for "≈": `fraction` of the larger group mean in absolute value, at least `fraction` (experiments/claims.py's
    δ, so that verdicts stay comparable)."""
    return fraction * max(abs(float(np.nanmean(a))), abs(float(np.nanmean(b))), 1.0)


def seed_correlation(per_seed: Sequence[np.ndarray]) -> float:
    """The mean over pairs of configs of the Pearson correlation, across seeds, of their per-seed values (configs
    without variance left out; NaN with fewer than two that vary). Pairing seeds removes variance from A − B only
    in proportion to this correlation: Var(A − B) = Var A + Var B − 2 ρ SD A SD B."""
    rows = [np.asarray(x, float) for x in per_seed]
    rows = [x for x in rows if len(x) > 2 and np.std(x) > 0]
    found = [float(np.corrcoef(x, y)[0, 1]) for x, y in itertools.combinations(rows, 2) if len(x) == len(y)]
    return float(np.mean(found)) if found else math.nan


def compare(name: str, a: np.ndarray, b: np.ndarray | float, expect: str, margin: float = math.nan,
            reading: str = "", reason: str = "") -> Verdict:
    """The claim "a `expect` b" on per-seed scores (b per seed, paired with a by index, or a constant), pending
    `judge`. `reason` non-empty: not measurable (the numbers are still given where there are any)."""
    a, b = paired(a, b)
    d = a - b
    numbers = {}
    if len(d):
        sd = float(np.std(d, ddof=1)) if len(d) > 1 else math.nan
        half = float(stats.t.ppf(0.975, len(d) - 1)) * sd / math.sqrt(len(d)) if len(d) > 1 else math.nan
        mean = float(np.mean(d))
        numbers = dict(n=len(d), mean_a=float(np.mean(a)), mean_b=float(np.mean(b)), diff=mean, low=mean - half,
                       high=mean + half, mean_d=mean, sd=sd, scores_a=tuple(map(float, a)),
                       scores_b=tuple(map(float, b)))
    base = Verdict(name, expect, reading, margin=margin, **numbers)
    if reason:
        return dataclasses.replace(base, verdict=NOT_MEASURABLE, reason=reason)
    if expect == "?":
        return dataclasses.replace(base, verdict=REPORTED)
    if len(d) < 2:
        return dataclasses.replace(base, verdict=INCONCLUSIVE, reason=f"{len(d)} paired seed(s): no variance")
    return dataclasses.replace(base, **paired_tests(d, expect, margin))


def compare_groups(name: str, a: Sequence[Config], b: Sequence[Config] | float, window: Window, expect: str,
                   margin: float = math.nan, per_config: Callable[[np.ndarray], np.ndarray] | None = None,
                   reading: str = "") -> Verdict:
    """`compare` on two groups of configs of one env (b: a group or a constant), scored per seed in `window`."""
    scores_a, reason_a = group_scores(a, window, per_config)
    scores_b, reason_b = group_scores(b, window, per_config) if not isinstance(b, (int, float)) else (float(b), "")
    text = "; ".join(t for t in (window.describe(), reading) if t)
    return compare(name, scores_a, scores_b, expect, margin, text, "; ".join(r for r in (reason_a, reason_b) if r))


def minimum_detectable_effect(expect: str, n: int, sd: float, alpha_first: float, power: float = POWER) -> float:
    """The effect the t test on n paired differences of sample SD `sd` detects with probability `power` at level
    `alpha_first` (the family's α/m), by the usual paired-design formula with t quantiles, df = n − 1:

    "<", ">", "≠": |mean(d)| ≥ (t_{1−α/2} + t_{power}) · sd / √n (two-sided);
    "≥": mean(d) ≥ −δ + (t_{1−α} + t_{power}) · sd / √n (one-sided, measured from −δ);
    "≈": the smallest margin δ that TOST establishes with that power when the true difference is 0,
         (t_{1−α} + t_{1−(1−power)/2}) · sd / √n.

    NaN where it does not apply (n < 2, or no variance, where the t test does not apply)."""
    if n < 2 or not sd > 0 or not alpha_first > 0 or expect not in ("<", ">", "≠", "≥", "≈"):
        return math.nan
    df, se = n - 1, sd / math.sqrt(n)
    level = stats.t.ppf(1 - alpha_first / 2, df) if expect in ("<", ">", "≠") else stats.t.ppf(1 - alpha_first, df)
    beta = stats.t.ppf(1 - (1 - power) / 2, df) if expect == "≈" else stats.t.ppf(power, df)
    return float((level + beta) * se)


# --- One report: Holm's correction per test, agreement, intersections ----------------------------------------


def holm(p: Sequence[float], alpha: float = ALPHA) -> tuple[np.ndarray, np.ndarray]:
    """Holm's step-down adjusted p-values and rejections at family-wise level `alpha`.

    The k-th smallest of m p-values is multiplied by m − k + 1, and the products are made non-decreasing in that
    order; a hypothesis is rejected where its adjusted p ≤ alpha. NaN entries are no hypothesis: they stay NaN,
    not rejected, and do not count in m."""
    p = np.asarray(p, float)
    adjusted = np.full(p.shape, np.nan)
    tested = np.flatnonzero(np.isfinite(p))
    order = tested[np.argsort(p[tested], kind="stable")]
    m = len(order)
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(p[order] * (m - np.arange(m))))
    return adjusted, np.isfinite(adjusted) & (adjusted <= alpha)


def _holm_bounded(points: Sequence[float], bounds: Sequence[tuple], alpha: float):
    """Holm over p's of which some are known only within bounds: Holm is monotone (smaller p's reject a superset),
    so the p's at their lower bounds reject everything that can be rejected, at their upper bounds only what must
    be. Per p: (adjusted p, adjusted bounds or (), rejected: True / False / None where the bounds straddle)."""
    lows = [b[0] if b else p for p, b in zip(points, bounds)]
    highs = [b[1] if b else p for p, b in zip(points, bounds)]
    adj_low, rej_low = holm(lows, alpha)
    adj_high, rej_high = holm(highs, alpha)
    adj, _ = holm([p if math.isfinite(p) else h for p, h in zip(points, highs)], alpha)
    some = any(bounds)
    return [(float(a) if math.isfinite(p) else math.nan, (float(lo), float(hi)) if some and hi - lo > 1e-15 else (),
             True if must else (None if can else False))
            for p, a, lo, hi, can, must in zip(points, adj, adj_low, adj_high, rej_low, rej_high)]


def agreed(verdict_t: str, verdict_flip: str) -> str:
    """Both tests' verdicts as one: the same verdict where they agree; "fragile" where one decides and the other
    does not or decides the other way; where one is unsettled (its p known only within bounds), fragile if the
    other decides, else inconclusive (neither is known to decide)."""
    if verdict_t == verdict_flip:
        return INCONCLUSIVE if verdict_t == UNSETTLED else verdict_t
    if UNSETTLED in (verdict_t, verdict_flip):
        other = verdict_flip if verdict_t == UNSETTLED else verdict_t
        return FRAGILE if other in DECIDED else INCONCLUSIVE
    return FRAGILE


def judge(comparisons: Sequence[Verdict], alpha: float = ALPHA) -> list[Verdict]:
    """The verdicts of one report's comparisons: each test corrected as one Holm family at level `alpha`, and the
    two verdicts combined by `agreed`.

    Each pending comparison contributes one hypothesis per test, the one `decide` picked (a TOST for "≈" counts
    once, by its larger one-sided p); the t test's zero-variance p of 1 counts like any other. Rejected: that test's
    verdict is what it decides; else inconclusive. Not measurable, reported and already-inconclusive comparisons
    are no hypothesis and do not count in m. Each comparison also gets the family's strictest threshold α/m, its
    minimum detectable effect there, and whether the sign-flip test could reject it at all: whether Holm rejects
    it with every sign-flip p of the family at its floor (the smallest p its n allows)."""
    pending = [i for i, c in enumerate(comparisons) if c.verdict == PENDING]
    out = list(comparisons)
    if not pending:
        return out
    mine = [comparisons[i] for i in pending]
    t = _holm_bounded([c.p for c in mine], [c.p_bounds for c in mine], alpha)
    flip = _holm_bounded([c.p_flip for c in mine], [c.p_flip_bounds for c in mine], alpha)
    _, reachable = holm([c.flip_floor if math.isfinite(c.flip_floor) else c.p_flip for c in mine], alpha)
    alpha_first = alpha / len(pending)

    def outcome(rejected, decides: str) -> str:
        return UNSETTLED if rejected is None else (decides or INCONCLUSIVE) if rejected else INCONCLUSIVE

    for i, c, (p_adj, p_adj_bounds, t_rejects), (f_adj, f_adj_bounds, f_rejects), reach in zip(
            pending, mine, t, flip, reachable):
        verdict_t, verdict_flip = outcome(t_rejects, c.decides), outcome(f_rejects, c.decides_flip)
        out[i] = dataclasses.replace(
            c, p_adj=p_adj, p_adj_bounds=p_adj_bounds, p_flip_adj=f_adj, p_flip_adj_bounds=f_adj_bounds,
            verdict_t=verdict_t, verdict_flip=verdict_flip, verdict=agreed(verdict_t, verdict_flip),
            alpha_first=alpha_first, flip_reachable=bool(reach),
            mde=minimum_detectable_effect(c.expect, c.n, c.sd, alpha_first))
    return out


def each_test_verdict(v: Verdict) -> tuple[str, str]:
    """The t test's and the sign-flip test's verdicts of a judged comparison (a comparison that is no hypothesis,
    e.g. not measurable, has its one verdict under both)."""
    return v.verdict_t or v.verdict, v.verdict_flip or v.verdict


@dataclasses.dataclass(frozen=True)
class Combined:
    """A sentence made of several judged comparisons ("each", "all", "any … performs better than …")."""

    name: str
    verdict: str
    reading: str
    parts: tuple[Verdict, ...]


def quorum_verdict(verdicts: Sequence[str], fraction: float = 1.0) -> str:
    """The verdict of a sentence from its parts' verdicts: `fraction` = 1, "each" (contradicted if any part is: one
    measured counterexample refutes "each"; else not measurable if any part is; supported if every part is; else
    inconclusive); below 1, "almost all" (supported when at least ⌊`fraction` · n⌋ of the n parts are, at least
    one: rounded down, so that "almost all" of 2 to 4 parts never needs every one of them, and `fraction` = 0 is
    "at least one"; contradicted when more than n minus that many are, not measurable when too many are to reach
    it, else inconclusive). A fragile part decides nothing: it counts as inconclusive; so does any other verdict,
    e.g. an env not run."""
    verdicts = list(verdicts)
    if PENDING in verdicts:
        raise ValueError("judge the report's comparisons before combining them")
    if fraction >= 1:
        return (CONTRADICTED if CONTRADICTED in verdicts else NOT_MEASURABLE if NOT_MEASURABLE in verdicts
                else SUPPORTED if verdicts and all(v == SUPPORTED for v in verdicts) else INCONCLUSIVE)
    need = max(1, math.floor(fraction * len(verdicts) + 1e-9))  # rounded down: "almost all" of 4 is 3, not 4
    count = {v: verdicts.count(v) for v in (SUPPORTED, CONTRADICTED, NOT_MEASURABLE)}
    return (SUPPORTED if verdicts and count[SUPPORTED] >= need
            else CONTRADICTED if count[CONTRADICTED] > len(verdicts) - need
            else NOT_MEASURABLE if count[NOT_MEASURABLE] > len(verdicts) - need else INCONCLUSIVE)


def claim_verdicts(parts: Sequence[Verdict], fraction: float = 1.0) -> tuple[str, str, str]:
    """A sentence judged under each test, then combined: (its verdict under the t test, under the sign-flip test,
    `agreed` of the two). Each test's verdict comes from its own part verdicts (`quorum_verdict`); an unsettled
    part is tried both ways (rejected and not), and the sentence is unsettled under that test where the two
    differ."""
    def under(which: int, decides: str) -> str:
        verdicts = [each_test_verdict(p)[which] for p in parts]
        if UNSETTLED not in verdicts:
            return quorum_verdict(verdicts, fraction)
        ways = {quorum_verdict([(getattr(p, decides) or INCONCLUSIVE) if v == UNSETTLED else v
                                for p, v in zip(parts, verdicts)], fraction),
                quorum_verdict([INCONCLUSIVE if v == UNSETTLED else v for v in verdicts], fraction)}
        return ways.pop() if len(ways) == 1 else UNSETTLED

    verdict_t, verdict_flip = under(0, "decides"), under(1, "decides_flip")
    return verdict_t, verdict_flip, agreed(verdict_t, verdict_flip)


def most_of(name: str, parts: Sequence[Verdict], fraction: float, reading: str = "") -> Combined:
    """"Almost all": `quorum_verdict` of the parts' verdicts at `fraction` (1: `all_of`)."""
    return Combined(name, quorum_verdict([p.verdict for p in parts], fraction), reading, tuple(parts))


def all_of(name: str, parts: Sequence[Verdict], reading: str = "") -> Combined:
    """The intersection of judged comparisons: contradicted if any part is (one measured counterexample refutes
    "each"), else not measurable if any part is, else supported if every part is, else inconclusive.

    Each part is already Holm-corrected in its report's family, so the claim errs only where a part does."""
    return Combined(name, quorum_verdict([p.verdict for p in parts], 1.0), reading, tuple(parts))


# --- Across environments ------------------------------------------------------------------------------------


def reference_ranges(scores: Mapping[str, Sequence[np.ndarray]]) -> dict[str, tuple[float, float]]:
    """Per env: the (min, max) over all the given per-seed scores (e.g. every config's) in that env."""
    out = {}
    for env, arrays in scores.items():
        values = np.concatenate([np.ravel(np.asarray(x, float)) for x in arrays])
        values = values[np.isfinite(values)]
        out[env] = (float(values.min()), float(values.max()))
    return out


def normalise(scores: np.ndarray, reference: tuple[float, float]) -> np.ndarray:
    """Scores mapped affinely so that the reference's low end is 0 and its high end 1 (all 0 if it is one point)."""
    low, high = reference
    scores = np.asarray(scores, float)
    return (scores - low) / (high - low) if high > low else np.zeros_like(scores)


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: the mean of the middle half, ⌊n/4⌋ values trimmed at each end (rliable's aggregate_iqm)."""
    return stats.trim_mean(np.asarray(scores, float), 0.25, axis=axis)


def probability_of_improvement(a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> float:
    """P(A > B), paired: per env the fraction of seeds where A_i beats B_i (ties count ½), averaged over envs.

    Agarwal et al. compare every run of A with every run of B (Mann–Whitney); under common random numbers seed i
    of A is compared with seed i of B."""
    return float(np.mean([np.mean((x > y) + 0.5 * (x == y)) for x, y in zip(a, b)]))


def stratified_bootstrap(a: Sequence[np.ndarray], b: Sequence[np.ndarray], reps: int = BOOTSTRAP_REPS,
                         seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Bootstrap replicates of IQM(A) − IQM(B) and of the paired probability of improvement: each env's seeds are
    resampled with replacement, the same seed indices for A and B (seeds stay paired; envs are strata)."""
    rng = np.random.default_rng(seed)
    draws = [rng.integers(0, len(x), size=(reps, len(x))) for x in a]
    a_star = [x[i] for x, i in zip(a, draws)]
    b_star = [y[i] for y, i in zip(b, draws)]
    diff = iqm(np.concatenate(a_star, axis=1), axis=1) - iqm(np.concatenate(b_star, axis=1), axis=1)
    poi = np.mean([np.mean((x > y) + 0.5 * (x == y), axis=1) for x, y in zip(a_star, b_star)], axis=0)
    return diff, poi


def randomisation_p(a: Sequence[np.ndarray], b: Sequence[np.ndarray], seed: int = 0) -> float:
    """Two-sided p of IQM(A) − IQM(B) under the null that A and B are exchangeable within each (env, seed) pair:
    every swap of the two labels in any of the pairs (all 2^pairs of them up to SIGN_FLIP_EXACT_MAX pairs, else
    SIGN_FLIP_DRAWS seeded random ones, p = (1 + hits) / (1 + draws)): the paired permutation test of the IQM
    difference, the across-env counterpart of `sign_flip_p`.

    This, not the bootstrap's tail, is the p of a permutation test: with 3 seeds per env the bootstrap
    distribution has few distinct values, and its tail is empty whenever every pair agrees."""
    x, y = np.concatenate(a), np.concatenate(b)
    observed = abs(iqm(x) - iqm(y))
    pairs, hits, chunk = len(x), 0, 1 << 15
    tol = 1e-12 * max(1.0, observed)

    def extreme(swap: np.ndarray) -> int:
        stat = np.abs(iqm(np.where(swap, y, x), axis=1) - iqm(np.where(swap, x, y), axis=1))
        return int(np.count_nonzero(stat >= observed - tol))

    if pairs <= SIGN_FLIP_EXACT_MAX:
        for start in range(0, 2 ** pairs, chunk):
            patterns = np.arange(start, min(2 ** pairs, start + chunk))
            hits += extreme(((patterns[:, None] >> np.arange(pairs)) & 1).astype(bool))
        return hits / 2 ** pairs
    rng = np.random.default_rng(seed)
    for start in range(0, SIGN_FLIP_DRAWS, chunk):
        hits += extreme(rng.random((min(chunk, SIGN_FLIP_DRAWS - start), pairs)) < 0.5)
    return (hits + 1) / (SIGN_FLIP_DRAWS + 1)


def label_swap_method(pairs: int, seed: int = 0) -> str:
    return (f"exact: all 2^{pairs} label swaps of the IQM difference" if pairs <= SIGN_FLIP_EXACT_MAX
            else f"Monte Carlo: {SIGN_FLIP_DRAWS:,} random label swaps of the IQM difference (seed {seed})")


ACROSS_MARGIN = 0.1  # "≈" across envs: within a tenth of each env's reference range


def across_envs(name: str, a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray], expect: str,
                reference: Mapping[str, tuple[float, float]] | None = None, reading: str = "", reason: str = "",
                reps: int = BOOTSTRAP_REPS, seed: int = 0) -> Verdict:
    """The claim "A `expect` B in general": per-seed group scores per env (paired by seed within each env),
    normalised per env by `reference` (default: the range of A's and B's per-seed scores in that env), then
    `across_normalised`. Pending `judge`."""
    if expect not in ("<", ">", "≈"):
        raise ValueError(f"an across-env claim is '<', '>' or '≈', not {expect!r}")
    if set(a) != set(b):
        raise ValueError(f"A and B cover different envs: {sorted(a)} vs {sorted(b)}")
    envs = list(a)
    reference = dict(reference or reference_ranges({e: (a[e], b[e]) for e in envs}))
    norm_a, norm_b = [], []
    for e in envs:
        x, y = paired(a[e], b[e])
        norm_a.append(normalise(x, reference[e]))
        norm_b.append(normalise(y, reference[e]))
    return across_normalised(name, norm_a, norm_b, expect, envs, reading, reason, reps, seed)


def across_normalised(name: str, norm_a: Sequence[np.ndarray], norm_b: Sequence[np.ndarray], expect: str,
                      envs: Sequence[str], reading: str = "", reason: str = "", reps: int = BOOTSTRAP_REPS,
                      seed: int = 0, slack: np.ndarray | None = None,
                      kept_label_swaps: tuple[float, str] | None = None) -> Verdict:
    """`across_envs` on normalised scores, per env (seeds paired by index): IQM over all env × seed scores, its
    stratified-bootstrap interval and the paired probability of improvement with its interval; the tests see the
    env × seed differences d of the normalised scores.

    "<" / ">": the t test on mean(d), and as the permutation test the label-swap test of the IQM difference
    (`randomisation_p`; `kept_label_swaps`: its (p, method) as computed before, instead of computing it again).
    "≈" ("no consistent difference"): TOST on mean(d) within ±ACROSS_MARGIN, by both tests (`paired_tests`); the
    numbers reported (means, difference, its 95 % t interval) are then those of that mean, the statistic tested,
    not the IQM. `slack`: each d_i known within ± slack_i (see `paired_tests`)."""
    text = "; ".join(t for t in (f"across {len(envs)} envs ({', '.join(envs)}): IQM of per-env normalised per-seed "
                                 f"scores, seeds paired within env", reading) if t)
    norm_a, norm_b = [np.asarray(x, float) for x in norm_a], [np.asarray(y, float) for y in norm_b]
    x, y = (np.concatenate(v) if v else np.zeros(0) for v in (norm_a, norm_b))
    base = Verdict(name, expect, text, n=len(x), scores_a=tuple(map(float, x)), scores_b=tuple(map(float, y)),
                   strata=tuple(len(v) for v in norm_a))
    if reason:
        return dataclasses.replace(base, verdict=NOT_MEASURABLE, reason=reason)
    if min(len(v) for v in norm_a) < 1 or len(x) < 2:
        return dataclasses.replace(base, verdict=INCONCLUSIVE, reason="an env without a paired seed")
    diff_star, poi_star = stratified_bootstrap(norm_a, norm_b, reps, seed)
    iqm_a, iqm_b = float(iqm(x)), float(iqm(y))
    diff = iqm_a - iqm_b
    low, high = np.quantile(diff_star, [0.025, 0.975])
    poi_low, poi_high = np.quantile(poi_star, [0.025, 0.975])
    d = x - y
    numbers = dict(mean_d=float(np.mean(d)), sd=float(np.std(d, ddof=1)), poi=probability_of_improvement(norm_a, norm_b),
                   poi_low=float(poi_low), poi_high=float(poi_high))
    if expect == "≈":
        mean_test = compare(name, x, y, "≈", ACROSS_MARGIN)
        iqm_a, iqm_b, diff, low, high = mean_test.mean_a, mean_test.mean_b, mean_test.diff, mean_test.low, mean_test.high
        base = dataclasses.replace(base, margin=ACROSS_MARGIN, reading=base.reading.replace(
            "IQM of per-env normalised per-seed scores", "mean of the paired differences of per-env normalised per-seed "
            "scores (TOST)"))
        tests = paired_tests(d, "≈", ACROSS_MARGIN, slack, seed=seed)
    else:
        tests = paired_tests(d, expect, math.nan, slack, seed=seed)
        decides = "" if diff == 0 else SUPPORTED if (diff > 0) == (expect == ">") else CONTRADICTED
        p_flip, method = kept_label_swaps or ((randomisation_p(norm_a, norm_b, seed) if decides else 1.0),
                                              label_swap_method(len(x), seed))
        tests.update(p_flip=p_flip, decides_flip=decides, p_flip_bounds=(), flip_method=method,
                     flip_floor=flip_floor(len(x), expect, label_swaps=True))
    return dataclasses.replace(base, mean_a=iqm_a, mean_b=iqm_b, diff=diff, low=float(low), high=float(high),
                               **numbers, **tests)


def compare_groups_across_envs(name: str, a: Mapping[str, Sequence[Config]], b: Mapping[str, Sequence[Config]],
                               window: Window, expect: str, reference: Mapping[str, tuple[float, float]] | None = None,
                               reading: str = "", reps: int = BOOTSTRAP_REPS, seed: int = 0) -> Verdict:
    """`across_envs` on groups of configs per env, scored per seed in `window`; not measurable if either group is
    not measurable in any env (the sentence is about every env, so none may be left out silently). Default
    reference: per env, the range of every config's per-seed window means (not only of the group means)."""
    if reference is None:
        reference = reference_ranges({env: [window_means(c, window) for c in (*a[env], *b[env])] for env in a})
    scores_a, scores_b, reasons = {}, {}, []
    for env in a:
        scores_a[env], reason_a = group_scores(a[env], window)
        scores_b[env], reason_b = group_scores(b[env], window)
        reasons += [f"{env}: {r}" for r in (reason_a, reason_b) if r]
    text = "; ".join(t for t in (window.describe(), reading) if t)
    return across_envs(name, scores_a, scores_b, expect, reference, text, "; ".join(reasons), reps, seed)
