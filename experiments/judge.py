"""A statistical judge of comparative claims, from the per-seed results of reproduction runs.

How a claim is judged, one idea per function:

* Seeds are the samples, paired across configs. Every config runs seeds 0..S−1 from the same base seed, so
  seed i of one config shares its environment and exploration stream with seed i of every other (common random
  numbers). A group that pools several configs is averaged within each seed first (`group_scores`), and "A > B" is
  judged on the per-seed differences d_i = A_i − B_i (`compare`): S seeds are S samples however many configs
  a group pools, and the large per-seed component that A and B share cancels in d_i.
* A window is a stretch of each seed's episode budget (`Window`, `FINAL`, `EARLY`). A group whose agents have
  made fewer than `MIN_UPDATES` updates by the window's end, or whose final window reaches into the warm-up, is
  "not measurable" there (`not_measurable`).
* All verdicts of one report are one family: Holm's step-down procedure keeps the probability of any wrong
  verdict in it at `ALPHA` (`holm`, `judge`).
* A sentence about each of several cases holds only where each of its comparisons does (`all_of`).
* A sentence about all tasks at once compares interquartile means of per-env normalised scores, in the manner of
  Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice" (`across_envs`).

Verdicts: "supported", "contradicted", "inconclusive", "not measurable", and "reported" for a difference whose
direction the thesis does not state (numbers only, outside the Holm family).

Pure numpy/scipy. The rliable package has the same IQM (scipy's 25 % trimmed mean), but it pulls in arch and
statsmodels (and its bootstrap module fails to import with arch 7.2 and pandas 3), and its probability of
improvement (Mann–Whitney over all pairs of runs) and per-algorithm bootstrap treat the two groups' seeds as
independent; here seeds stay paired, so the few lines are written out.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Sequence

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
RANDOMISATION_DRAWS = 20_000  # Monte Carlo label swaps when exact enumeration (2^pairs) would exceed 2^16

SUPPORTED, CONTRADICTED, INCONCLUSIVE = "supported", "contradicted", "inconclusive"
NOT_MEASURABLE, REPORTED, PENDING = "not measurable", "reported", "pending"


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


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One comparison: the reading taken, the numbers behind it, and (after `judge`) its verdict.

    diff, low, high: mean of the per-seed differences A_i − B_i and its 95 % t interval (unadjusted); across envs,
    IQM(A) − IQM(B) and its stratified-bootstrap 95 % interval ("≈": the mean of the paired normalised differences
    and its t interval, what its TOST tests). p: the raw p of the test whose rejection would
    conclude `decides`; p_adj: that p after Holm's correction over the report."""

    name: str
    expect: str  # ">", "<", "≈", "≠", "≥" (A not below B by more than the margin), "?"
    reading: str  # how the sentence is read where it is ambiguous: window, statistic, margin, pooling
    verdict: str = PENDING
    reason: str = ""  # why not measurable (or, inconclusive before any test, why untestable)
    n: int = 0  # paired seeds (across envs: env × seed pairs)
    mean_a: float = math.nan  # across envs: IQM of A's normalised scores
    mean_b: float = math.nan
    diff: float = math.nan
    low: float = math.nan
    high: float = math.nan
    margin: float = math.nan  # δ of "≈" / "≠"
    p: float = math.nan
    p_adj: float = math.nan
    decides: str = ""  # SUPPORTED or CONTRADICTED: what rejecting the tested hypothesis concludes
    poi: float = math.nan  # across envs: paired probability of improvement P(A > B), with its bootstrap interval
    poi_low: float = math.nan
    poi_high: float = math.nan


def one_sided_p(d: np.ndarray, null: float, greater: bool) -> float:
    """p of the one-sample t test of H0: mean(d) ≤ null against mean(d) > null (greater), or the mirror.

    The t test is what 3 seeds afford: a bootstrap of 3 values has 10 distinct resamples and a sign-flip test's
    smallest two-sided p is 2/2³ = 0.25; the t test buys power with its assumption of normal differences."""
    n, mean = len(d), float(np.mean(d))
    se = float(np.std(d, ddof=1)) / math.sqrt(n)
    t = (mean - null) / se if se > 0 else math.copysign(math.inf, mean - null) if mean != null else 0.0
    return float(stats.t.sf(t, n - 1) if greater else stats.t.cdf(t, n - 1))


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


def tested_hypothesis(d: np.ndarray, expect: str, margin: float) -> tuple[float, str]:
    """The p of the one test whose rejection would decide the claim, and what it would decide.

    ">" / "<": the two-sided t test of mean(d) = 0 (2 × the smaller one-sided p), decided by the sign of mean(d):
      supported on the claimed side, contradicted on the other, each wrong at most α.
    "≈": TOST, equivalence within ±margin (the larger of the two one-sided p's against −δ and +δ), supports; the
      two-sided test that mean(d) lies outside ±δ contradicts. At most one of the two is below ½, and only the
      one whose hypothesis is false can err, so the smaller p is the test.
    "≠": the two-sided test of 0 supports, TOST contradicts.
    "≥" (non-inferiority, "performs well" against a baseline): the one-sided test of mean(d) ≤ −δ supports, the
      one-sided test of mean(d) ≥ −δ contradicts; the smaller of the two p's is the test."""
    above, below = one_sided_p(d, 0.0, True), one_sided_p(d, 0.0, False)
    two_sided = min(1.0, 2 * min(above, below))
    if expect in ("<", ">"):
        mean = float(np.mean(d))
        if mean == 0:
            return 1.0, ""
        return two_sided, SUPPORTED if (mean > 0) == (expect == ">") else CONTRADICTED
    if not margin > 0:
        raise ValueError(f"{expect!r} needs a margin δ > 0")
    tost = max(one_sided_p(d, -margin, True), one_sided_p(d, margin, False))
    outside = min(1.0, 2 * min(one_sided_p(d, margin, True), one_sided_p(d, -margin, False)))
    if expect == "≈":
        return (tost, SUPPORTED) if tost <= outside else (outside, CONTRADICTED)
    if expect == "≠":
        return (two_sided, SUPPORTED) if two_sided <= tost else (tost, CONTRADICTED)
    if expect == "≥":
        above, below = one_sided_p(d, -margin, True), one_sided_p(d, -margin, False)
        return (above, SUPPORTED) if above <= below else (below, CONTRADICTED)
    raise ValueError(f"unknown direction {expect!r}")


def compare(name: str, a: np.ndarray, b: np.ndarray | float, expect: str, margin: float = math.nan,
            reading: str = "", reason: str = "") -> Verdict:
    """The claim "a `expect` b" on per-seed scores (b per seed, paired with a by index, or a constant), pending
    `judge`. `reason` non-empty: not measurable (the numbers are still given where there are any)."""
    a, b = paired(a, b)
    d = a - b
    numbers = {}
    if len(d):
        half = (float(stats.t.ppf(0.975, len(d) - 1)) * float(np.std(d, ddof=1)) / math.sqrt(len(d))
                if len(d) > 1 else math.nan)
        mean = float(np.mean(d))
        numbers = dict(n=len(d), mean_a=float(np.mean(a)), mean_b=float(np.mean(b)), diff=mean, low=mean - half,
                       high=mean + half)
    base = Verdict(name, expect, reading, margin=margin, **numbers)
    if reason:
        return dataclasses.replace(base, verdict=NOT_MEASURABLE, reason=reason)
    if expect == "?":
        return dataclasses.replace(base, verdict=REPORTED)
    if len(d) < 2:
        return dataclasses.replace(base, verdict=INCONCLUSIVE, reason=f"{len(d)} paired seed(s): no variance")
    p, decides = tested_hypothesis(d, expect, margin)
    return dataclasses.replace(base, p=p, decides=decides)


def compare_groups(name: str, a: Sequence[Config], b: Sequence[Config] | float, window: Window, expect: str,
                   margin: float = math.nan, per_config: Callable[[np.ndarray], np.ndarray] | None = None,
                   reading: str = "") -> Verdict:
    """`compare` on two groups of configs of one env (b: a group or a constant), scored per seed in `window`."""
    scores_a, reason_a = group_scores(a, window, per_config)
    scores_b, reason_b = group_scores(b, window, per_config) if not isinstance(b, (int, float)) else (float(b), "")
    text = "; ".join(t for t in (window.describe(), reading) if t)
    return compare(name, scores_a, scores_b, expect, margin, text, "; ".join(r for r in (reason_a, reason_b) if r))


# --- One report: Holm's correction, intersections -----------------------------------------------------------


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


def judge(comparisons: Sequence[Verdict], alpha: float = ALPHA) -> list[Verdict]:
    """The verdicts of one report's comparisons, as one Holm family at level `alpha`.

    Each pending comparison contributes one hypothesis, the one `tested_hypothesis` picked (a TOST for "≈"
    counts once, by its larger one-sided p). Rejected: the verdict is what that test decides; else inconclusive.
    Not measurable, reported and already-inconclusive comparisons are no hypothesis and do not count in m."""
    pending = [i for i, c in enumerate(comparisons) if c.verdict == PENDING]
    adjusted, rejected = holm([comparisons[i].p for i in pending], alpha)
    out = list(comparisons)
    for i, p_adj, reject in zip(pending, adjusted, rejected):
        out[i] = dataclasses.replace(out[i], p_adj=float(p_adj), verdict=out[i].decides if reject else INCONCLUSIVE)
    return out


@dataclasses.dataclass(frozen=True)
class Combined:
    """A sentence made of several judged comparisons ("each", "all", "any … performs better than …")."""

    name: str
    verdict: str
    reading: str
    parts: tuple[Verdict, ...]


def most_of(name: str, parts: Sequence[Verdict], fraction: float, reading: str = "") -> Combined:
    """"Almost all": supported when at least `fraction` of the parts are supported, contradicted when more than
    1 − `fraction` are contradicted (then `fraction` cannot be reached), not measurable when too many parts are
    not measurable to reach it, else inconclusive. fraction = 1 is `all_of`."""
    if fraction >= 1:
        return all_of(name, parts, reading)
    verdicts = [p.verdict for p in parts]
    if PENDING in verdicts:
        raise ValueError("judge the report's comparisons before combining them")
    need = math.ceil(fraction * len(verdicts) - 1e-9)
    count = {v: verdicts.count(v) for v in (SUPPORTED, CONTRADICTED, NOT_MEASURABLE)}
    verdict = (SUPPORTED if verdicts and count[SUPPORTED] >= need
               else CONTRADICTED if count[CONTRADICTED] > len(verdicts) - need
               else NOT_MEASURABLE if count[NOT_MEASURABLE] > len(verdicts) - need else INCONCLUSIVE)
    return Combined(name, verdict, reading, tuple(parts))


def all_of(name: str, parts: Sequence[Verdict], reading: str = "") -> Combined:
    """The intersection of judged comparisons: contradicted if any part is (one measured counterexample refutes
    "each"), else not measurable if any part is, else supported if every part is, else inconclusive.

    Each part is already Holm-corrected in its report's family, so the claim errs only where a part does."""
    verdicts = [p.verdict for p in parts]
    if PENDING in verdicts:
        raise ValueError("judge the report's comparisons before combining them")
    verdict = (CONTRADICTED if CONTRADICTED in verdicts else NOT_MEASURABLE if NOT_MEASURABLE in verdicts
               else SUPPORTED if verdicts and all(v == SUPPORTED for v in verdicts) else INCONCLUSIVE)
    return Combined(name, verdict, reading, tuple(parts))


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
    every swap of the two labels in any of the pairs (all 2^pairs of them up to 2^16, else RANDOMISATION_DRAWS
    random ones).

    This, not the bootstrap's tail, is the p Holm gets: with 3 seeds per env the bootstrap distribution has few
    distinct values, and its tail is empty whenever every pair agrees, which Holm would read as certainty."""
    x, y = np.concatenate(a), np.concatenate(b)
    observed = abs(iqm(x) - iqm(y))
    pairs = len(x)
    if pairs <= 16:
        swap = ((np.arange(2 ** pairs)[:, None] >> np.arange(pairs)) & 1).astype(bool)
    else:
        swap = np.random.default_rng(seed).random((RANDOMISATION_DRAWS, pairs)) < 0.5
    stat = np.abs(iqm(np.where(swap, y, x), axis=1) - iqm(np.where(swap, x, y), axis=1))
    hits = int(np.sum(stat >= observed - 1e-12 * max(1.0, observed)))
    return hits / len(swap) if pairs <= 16 else (hits + 1) / (len(swap) + 1)


ACROSS_MARGIN = 0.1  # "≈" across envs: within a tenth of each env's reference range


def across_envs(name: str, a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray], expect: str,
                reference: Mapping[str, tuple[float, float]] | None = None, reading: str = "", reason: str = "",
                reps: int = BOOTSTRAP_REPS, seed: int = 0) -> Verdict:
    """The claim "A `expect` B in general": per-seed group scores per env (paired by seed within each env),
    normalised per env by `reference` (default: the range of A's and B's per-seed scores in that env), compared by
    IQM over all env × seed scores. Interval: stratified bootstrap; p (for Holm): `randomisation_p`; also the paired
    probability of improvement with its bootstrap interval. Pending `judge`.

    "≈" ("no consistent difference"): TOST on the mean of the paired normalised differences (every env × seed
    pair one sample) within ±ACROSS_MARGIN, a randomisation test having no equivalence form; then the numbers
    reported (means, difference, its 95 % t interval) are those of that mean, the statistic tested, not the IQM."""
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
    text = "; ".join(t for t in (f"across {len(envs)} envs ({', '.join(envs)}): IQM of per-env normalised per-seed "
                                 f"scores, seeds paired within env", reading) if t)
    base = Verdict(name, expect, text, n=sum(len(x) for x in norm_a))
    if reason:
        return dataclasses.replace(base, verdict=NOT_MEASURABLE, reason=reason)
    if min(len(x) for x in norm_a) < 1:
        return dataclasses.replace(base, verdict=INCONCLUSIVE, reason="an env without a paired seed")
    diff_star, poi_star = stratified_bootstrap(norm_a, norm_b, reps, seed)
    iqm_a, iqm_b = float(iqm(np.concatenate(norm_a))), float(iqm(np.concatenate(norm_b)))
    diff = iqm_a - iqm_b
    low, high = np.quantile(diff_star, [0.025, 0.975])
    poi_low, poi_high = np.quantile(poi_star, [0.025, 0.975])
    if expect == "≈":
        d = np.concatenate(norm_a) - np.concatenate(norm_b)
        p, decides = tested_hypothesis(d, "≈", ACROSS_MARGIN) if len(d) > 1 else (1.0, "")
        mean_test = compare(name, np.concatenate(norm_a), np.concatenate(norm_b), "≈", ACROSS_MARGIN)
        iqm_a, iqm_b, diff, low, high = mean_test.mean_a, mean_test.mean_b, mean_test.diff, mean_test.low, mean_test.high
        base = dataclasses.replace(base, margin=ACROSS_MARGIN, reading=base.reading.replace(
            "IQM of per-env normalised per-seed scores", "mean of the paired differences of per-env normalised per-seed "
            "scores (TOST)"))
    else:
        decides = "" if diff == 0 else SUPPORTED if (diff > 0) == (expect == ">") else CONTRADICTED
        p = randomisation_p(norm_a, norm_b, seed) if decides else 1.0
    return dataclasses.replace(base, mean_a=iqm_a, mean_b=iqm_b, diff=diff, low=float(low), high=float(high),
                               p=p, decides=decides, poi=probability_of_improvement(norm_a, norm_b),
                               poi_low=float(poi_low), poi_high=float(poi_high))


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
