"""The comparative sentences of the thesis's Chapter 7 and Appendix B as data, and the one evaluator.

A claim names the thesis's sentence (a short quote and its section), the figures
whose runs test it, the envs (one verdict per env), a per-seed statistic, two
groups of configs (regular expressions over the variant labels of
experiments/reproduce.py, or a constant), and the expected direction:

  ">" / "<"   group A above / below group B
  "≈"         no substantial difference: |A − B| within `margin` × max(|A|, |B|, 1)
  "≠"         A differs from B (either way)
  "?"         no direction stated: the difference is only reported

Criterion (the same for every claim): each seed of each config in a group is one
sample (a group of several configs pools them), and a Welch t-interval at 95 % is
put on mean(A) − mean(B) (Welch–Satterthwaite degrees of freedom; a one-sample
t-interval against a constant). ">" *holds* when the interval lies above 0 and is
*contradicted* when it lies below 0; "≈" holds when it lies inside ±δ and is
contradicted when it lies outside it; "≠" holds when it excludes 0 and is
contradicted when it lies inside ±δ. Anything else is *inconclusive*: with 3
seeds only large, consistent differences can decide a claim.

Statistics (per seed):
  final          mean return of the last 100 counted episodes (the table's number)
  early          mean return of the first 20 % of the counted episodes (speed of learning)
  spread         |final − the config's mean final| (Levene's deviation: a smaller mean = less variance across seeds)
  metric:NAME    updates.csv metric NAME averaged over the last 10 % of its rows
  nonmax_weight  mean possibility weight of all members but the most possible one, in the last logged chunk
                 (updates.csv averages each chunk of log_every env steps)
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

# design.md's table: where the thesis's published PyTorch code differs from its prose (possjax follows the prose).
CODE_MV_LOSS = "thesis code: the MV-PDQN \"KL\" loss is (μ−y)² + σ², the target variance unused (possjax: the KL of Alg. 1)"
CODE_CONSERVATIVE = "thesis code: conservative target min_j max_a Q_j⁻ (possjax: max_a min_j, §4.1.2)"
CODE_EMA = ("thesis code: EMA update drops the prior (ℓ_i / max_j p_j ℓ_j), caps at 1 and floors every weight at 0.001 "
            "(possjax: max(α p_old, p ℓ / max p ℓ), §4.2, no floor)")
CODE_MODEL_BASED = ("thesis code: model-based agents update every env step and use the imagined target with "
                    "probability 0.1, soft update once per episode (possjax: train every 10, plan every 50, §6.3)")
CODE_CUBE = "thesis code: neighbours drawn from the cube [−ε, ε]^d (possjax: the Euclidean ε-ball)"
CODE_SPARSE_LL = ("thesis code: SparseLunarLander pays +1 while still awake (crash, out of bounds) and −1 at rest, "
                  "no step limit (possjax: +1 at rest, −1 otherwise, 1000-step limit)")


@dataclasses.dataclass(frozen=True)
class Claim:
    id: str
    figures: tuple[str, ...]  # reproduce figures whose runs evaluate it
    section: str
    quote: str
    envs: tuple[str, ...]
    statistic: str
    a: str  # regex over variant labels
    b: str | float  # regex, or a constant
    expect: str  # ">", "<", "≈", "≠", "?"
    margin: float = 0.1
    code_note: str = ""


ENS, DQN, MEV, LOGVAR, PDQN = r"^ens ", r"^DQN$", r"^MV-PDQN mev$", r"^MV-PDQN logvar", r"^MV-PDQN"
UPDATED, NO_UPDATE = r"^ens \S+ (bayes|ema) ", r"^ens \S+ none "
DISCRETE = ("cartpole", "stochastic_cartpole", "lunar_lander", "sparse_lunar_lander")
CONTINUOUS = ("hopper", "sparse_hopper", "walker2d", "sparse_walker2d")

CLAIMS: tuple[Claim, ...] = (
    # --- §7.1, Figure 7.1 ---
    Claim("mev_beats_logvar", ("fig7_1",), "§7.1", "the log-weighted exploration performs worse than max-expected",
          ("cartpole", "lunar_lander", "sparse_lunar_lander"), "final", MEV, LOGVAR, ">", code_note=CODE_MV_LOSS),
    Claim("mev_best_deterministic", ("fig7_1",), "§7.1",
          "In the three deterministic environments […] the max-expected action performs the best—except in CartPole-v1",
          ("lunar_lander", "sparse_lunar_lander"), "final", MEV, DQN, ">", code_note=CODE_MV_LOSS),
    Claim("cartpole_greedy_better", ("fig7_1",), "§7.1",
          "The underperformance in CartPole […] whereas a greedy algorithm performs better",
          ("cartpole",), "final", DQN, MEV, ">", code_note=CODE_MV_LOSS),
    Claim("dqn_beats_possibilistic_stochastic", ("fig7_1",), "§7.1",
          "In Stochastic CartPole […] DQN clearly performs better than the possibilistic variants",
          ("stochastic_cartpole",), "final", DQN, PDQN, ">", code_note=CODE_MV_LOSS),
    # --- §7.2, Figure 7.2 / B.1 ---
    Claim("ensemble_lower_seed_variance", ("fig7_2",), "§7.2",
          "the ensemble approach has less variance in cumulative rewards compared to the single-network methods in all "
          "environments", DISCRETE, "spread", ENS, DQN, "<"),
    Claim("ensemble_slower_learning", ("fig7_2",), "§7.2", "they exhibit slower learning curves",
          DISCRETE, "early", ENS, DQN, "<"),
    Claim("ensemble_beats_single_sparse_ll", ("fig7_2",), "§7.2",
          "in the sparse environment of Sparse Lunar Lander, […] the ensemble drastically outperforms the single-network "
          "methods", ("sparse_lunar_lander",), "final", ENS, DQN, ">", code_note=CODE_SPARSE_LL),
    Claim("ensemble_better_asymptote", ("fig7_2",), "§7.2",
          "especially clear in Lunar Lander and Stochastic CartPole, where ensemble methods outperform single-network "
          "approaches", ("lunar_lander", "stochastic_cartpole"), "final", ENS, DQN, ">"),
    Claim("update_beats_none", ("fig7_2",), "§7.2",
          "in CartPole and Lunar Lander, any update method performs better than no update",
          ("cartpole", "lunar_lander"), "final", UPDATED, NO_UPDATE, ">", code_note=CODE_EMA),
    Claim("update_reduces_disagreement", ("fig7_2",), "§7.2",
          "in CartPole it quickly isolates the strongest network, reducing ensemble disagreement",
          ("cartpole",), "metric:disagreement", UPDATED, NO_UPDATE, "<", code_note=CODE_EMA),
    Claim("ema_edge_lunar_lander", ("fig7_2",), "§7.2",
          "in LunarLander the EMA's smoother weighting gives a slight performance edge",
          ("lunar_lander",), "final", r"^ens \S+ ema ", r"^ens \S+ bayes ", ">", code_note=CODE_EMA),
    Claim("weights_collapse", ("fig7_2", "figB2"), "§7.2, Fig. B.2",
          "only one single network remains possible whereas the possibilities of the remaining networks quickly tend to 0",
          DISCRETE, "nonmax_weight", UPDATED, 0.05, "<", code_note=CODE_EMA),
    Claim("target_little_difference", ("fig7_2",), "§7.2",
          "The choice of Bellman target (conservative vs. Independent) […] does not seem to have a massive consistent "
          "difference", DISCRETE, "final", r"^ens conservative ", r"^ens independent ", "≈", code_note=CODE_CONSERVATIVE),
    Claim("independent_better_cartpole", ("fig7_2",), "§7.2",
          "In CartPole, […] the independent, unstable yet greedy optimistic method seems to perform slightly better",
          ("cartpole",), "final", r"^ens independent ", r"^ens conservative ", ">", code_note=CODE_CONSERVATIVE),
    Claim("action_rule_little_difference", ("fig7_2",), "§7.2",
          "Both action selection methods seem to perform very similarly", DISCRETE, "final", r" mev$", r" vote$", "≈"),
    # --- Appendix B ---
    Claim("ema_smoother_weights", ("figB2",), "§7.2, Fig. B.2", "the EMA's smoother weighting",
          ("cartpole",), "metric:weight_mean", r" ema ", r" bayes ", ">", code_note=CODE_EMA),
    Claim("disagreement_by_target", ("figB3",), "Fig. B.3",
          "Ensemble disagreement over time: conservative vs. independent update, without possibility updates",
          ("cartpole",), "metric:disagreement", r"^ens conservative ", r"^ens independent ", "?",
          code_note=CODE_CONSERVATIVE),
    Claim("atomic_policy_depends_on_sigma", ("figB5",), "App. B, Fig. B.5",
          "we highlight the sensitivity of the converges policy to the Gaussian-kernel similarity parameter σ",
          ("two_state",), "metric:greedy_action_0", r"sigma=3\.0$", r"sigma=0\.1$", "≠"),
    # --- §7.3, Figure 7.3, B.6 ---
    Claim("model_based_below_ddpg", ("fig7_3",), "§7.3",
          "In general, the possibilistic model based approaches underperform the DDPG baselines",
          CONTINUOUS, "final", r"^(zerostep|onestep) ", r"^DDPG$", "<", code_note=CODE_MODEL_BASED),
    Claim("model_based_higher_variance", ("fig7_3",), "§7.3",
          "the higher variance in the performance of model based approaches", CONTINUOUS, "spread",
          r"^(zerostep|onestep) ", r"^DDPG$", ">", code_note=CODE_MODEL_BASED),
    Claim("gaussian_beats_quantile_hopper", ("fig7_3",), "§7.3",
          "In Hopper, the Gaussian sampling seems to outperform Uniform sampling", ("hopper",), "final",
          r" gaussian$", r" quantile$", ">", code_note=CODE_MODEL_BASED),
    Claim("gaussian_quantile_same_walker", ("fig7_3",), "§7.3",
          "there is no difference for performance in Walker2d", ("walker2d",), "final", r" gaussian$", r" quantile$", "≈",
          code_note=CODE_MODEL_BASED),
    Claim("small_radius_better", ("figB6",), "§7.3, Fig. B.6",
          "ε = 0.01 significantly overperforms ε = 0.05", ("hopper", "sparse_hopper"), "final",
          r"^zerostep gaussian$", r"eps=0\.05$", ">", code_note=CODE_CUBE),
    # --- Beyond the thesis: Chapter 8's future work, as the hypothesis that each idea helps ---
    Claim("mv_ensemble_beats_pdqn", ("beyond_uncertainty",), "Ch. 8",
          "maintaining an ensemble of mean–variance networks could be beneficial", ("stochastic_cartpole",), "final",
          r"^mv-ens$", MEV, ">"),
    Claim("mv_ensemble_beats_ensemble", ("beyond_uncertainty",), "Ch. 8",
          "maintaining an ensemble of mean–variance networks could be beneficial", ("stochastic_cartpole",), "final",
          r"^mv-ens$", r"^ens conservative ema mev$", ">"),
    Claim("count_variance_helps_pdqn", ("beyond_uncertainty",), "Ch. 8",
          "scaling the variance according to the visitation count […] tighter and more realistic uncertainty bounds",
          ("stochastic_cartpole",), "final", r"^MV-PDQN mev count$", MEV, ">"),
    Claim("count_variance_helps_mv_ensemble", ("beyond_uncertainty",), "Ch. 8",
          "scaling the variance according to the visitation count […] tighter and more realistic uncertainty bounds",
          ("stochastic_cartpole",), "final", r"^mv-ens count$", r"^mv-ens$", ">"),
    Claim("mev_sup_vs_mev", ("beyond_mev",), "§3.2.3 (Lemma 1)",
          "the maximum expected value (possjax: q*·π(q*), where the thesis ranks by the maximiser q*)",
          ("lunar_lander",), "final", r"^MV-PDQN mev_sup$", MEV, "?"),
    Claim("mev_sup_relative_vs_mev", ("beyond_mev",), "§3.2.3 (Lemma 1)",
          "the maximum expected value, measured from a baseline b(s) = min_a μ(s, a) (shift-invariant)",
          ("lunar_lander",), "final", r"^MV-PDQN mev_sup_relative$", MEV, "?"),
    Claim("resampling_costs_no_return", ("beyond_resample",), "Ch. 8",
          "since many networks become impossible, dynamically resizing the ensemble could improve computational "
          "performance", ("cartpole",), "final", r" resample$", r"^ens conservative ema mev$", "≈"),
)


def for_figure(figure: str) -> list[Claim]:
    return [c for c in CLAIMS if figure in c.figures]


@dataclasses.dataclass
class Result:
    claim: str
    section: str
    quote: str
    env: str
    statistic: str
    a: str
    b: str
    expect: str
    verdict: str  # holds, contradicted, inconclusive, not run
    mean_a: float = float("nan")
    mean_b: float = float("nan")
    diff: float = float("nan")
    low: float = float("nan")
    high: float = float("nan")
    n_a: int = 0
    n_b: int = 0
    delta: float = float("nan")
    code_note: str = ""


def per_seed(run, statistic: str) -> np.ndarray:
    """The samples one run contributes to a group: one per seed."""
    if statistic == "final":
        return run.final()
    if statistic == "early":
        return np.array([r[: max(1, len(r) // 5)].mean() if len(r) else np.nan for r in run.returns])
    if statistic == "spread":
        final = run.final()
        return np.abs(final - np.nanmean(final))
    if statistic.startswith("metric:"):
        return run.metric(statistic.split(":", 1)[1])
    if statistic == "nonmax_weight":
        w = np.sort(run.member_weights(), axis=1)
        return w[:, :-1].mean(axis=1)
    raise ValueError(f"unknown statistic {statistic!r}")


def welch_interval(a: np.ndarray, b: np.ndarray | float, level: float = 0.95) -> tuple[float, float, float]:
    """mean(a) − mean(b) and its Welch t-interval (b a constant: the one-sample t-interval)."""
    from scipy import stats

    a = np.asarray(a, float)
    diff_const = not isinstance(b, np.ndarray)
    va = a.var(ddof=1) / len(a) if len(a) > 1 else 0.0
    if diff_const:
        diff, se2, df = a.mean() - float(b), va, max(len(a) - 1, 1)
    else:
        vb = b.var(ddof=1) / len(b) if len(b) > 1 else 0.0
        diff, se2 = a.mean() - b.mean(), va + vb
        dof_terms = (va ** 2 / (len(a) - 1) if len(a) > 1 else 0.0) + (vb ** 2 / (len(b) - 1) if len(b) > 1 else 0.0)
        df = se2 ** 2 / dof_terms if dof_terms > 0 else max(len(a) + len(b) - 2, 1)
    half = float(stats.t.ppf(0.5 + level / 2, df)) * np.sqrt(se2) if se2 > 0 else 0.0
    return float(diff), float(diff - half), float(diff + half)


def verdict(expect: str, low: float, high: float, delta: float) -> str:
    if expect == ">":
        return "holds" if low > 0 else "contradicted" if high < 0 else "inconclusive"
    if expect == "<":
        return "holds" if high < 0 else "contradicted" if low > 0 else "inconclusive"
    if expect == "≈":
        return "holds" if -delta < low and high < delta else "contradicted" if low > delta or high < -delta \
            else "inconclusive"
    if expect == "≠":
        return "holds" if low > 0 or high < 0 else "contradicted" if -delta < low and high < delta else "inconclusive"
    if expect == "?":
        return "reported"
    raise ValueError(f"unknown direction {expect!r}")


def evaluate(claim: Claim, runs: list) -> list[Result]:
    """One result per env of the claim, from the runs (RunData) of that env."""
    results = []
    for env in claim.envs:
        mine = [r for r in runs if r.env == env]
        group_a = [r for r in mine if re.search(claim.a, r.label)]
        group_b = [r for r in mine if re.search(claim.b, r.label)] if isinstance(claim.b, str) else None
        base = dict(claim=claim.id, section=claim.section, quote=claim.quote, env=env, statistic=claim.statistic,
                    a=claim.a, b=str(claim.b), expect=claim.expect, code_note=claim.code_note)
        if not mine:
            continue  # the env was not part of this reproduction
        if not group_a or group_b == []:
            results.append(Result(**base, verdict="not run"))
            continue
        a = np.concatenate([per_seed(r, claim.statistic) for r in group_a])
        b = np.concatenate([per_seed(r, claim.statistic) for r in group_b]) if group_b is not None else float(claim.b)
        a = a[np.isfinite(a)]
        if isinstance(b, np.ndarray):
            b = b[np.isfinite(b)]
        if len(a) == 0 or (isinstance(b, np.ndarray) and len(b) == 0):
            results.append(Result(**base, verdict="not run"))
            continue
        diff, low, high = welch_interval(a, b)
        mean_b = float(np.mean(b))
        delta = claim.margin * max(abs(float(a.mean())), abs(mean_b), 1.0)
        results.append(Result(**base, verdict=verdict(claim.expect, low, high, delta), mean_a=float(a.mean()),
                              mean_b=mean_b, diff=diff, low=low, high=high, n_a=len(a),
                              n_b=len(b) if isinstance(b, np.ndarray) else 0, delta=delta))
    return results


def evaluate_all(claims: list[Claim], runs: list) -> list[Result]:
    return [r for c in claims for r in evaluate(c, runs)]


def markdown(results: list[Result]) -> str:
    if not results:
        return "No comparative sentence of the thesis is evaluated on this figure's runs.\n"
    counts = {v: sum(r.verdict == v for r in results) for v in ("holds", "contradicted", "inconclusive", "reported", "not run")}
    lines = [", ".join(f"{n} {v}" for v, n in counts.items() if n) + ".", "",
             "Criterion: Welch 95 % t-interval of mean(A) − mean(B) over seeds (each seed of each config one sample); "
             "see experiments/claims.py.", "",
             "| claim | thesis (section) | env | statistic | A | B | expect | A | B | A − B [95 % CI] | verdict | "
             "thesis code differs |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if r.verdict == "not run":
            numbers = "| – | – | – "
        else:
            numbers = f"| {r.mean_a:.3g} (n={r.n_a}) | {r.mean_b:.3g}" + (f" (n={r.n_b})" if r.n_b else "") + \
                      f" | {r.diff:.3g} [{r.low:.3g}, {r.high:.3g}]" + (f" (δ={r.delta:.3g})" if r.expect in "≈≠" else "") + " "
        a, b = r.a.replace("|", "\\|"), r.b.replace("|", "\\|")
        lines.append(f"| {r.claim} | “{r.quote}” ({r.section}) | {r.env} | {r.statistic} | `{a}` | `{b}` | {r.expect} "
                     f"{numbers}| **{r.verdict}** | {r.code_note} |")
    return "\n".join(lines) + "\n"


def side_by_side(results: dict[str, list[Result]]) -> str:
    """The same claims judged on each protocol's runs (keys: protocol names, e.g. paper and thesis_code)."""
    protocols = list(results)
    rows: dict[tuple[str, str], dict[str, Result]] = {}
    for protocol, found in results.items():
        for r in found:
            rows.setdefault((r.claim, r.env), {})[protocol] = r
    if not rows:
        return "No comparative sentence of the thesis is evaluated on this figure's runs.\n"
    head = "| claim | thesis (section) | env | statistic | expect | " + " | ".join(
        f"{p}: A − B [95 % CI] | {p}: verdict" for p in protocols) + " |"
    lines = [f"The thesis's claims judged on the runs of each protocol ({', '.join(protocols)}); "
             "criterion as in claims.md (experiments/claims.py).", "", head,
             "|" + "---|" * (5 + 2 * len(protocols))]
    for by_protocol in rows.values():
        first = next(iter(by_protocol.values()))
        cells = []
        for p in protocols:
            r = by_protocol.get(p)
            if r is None or r.verdict == "not run":
                cells += ["–", "not run"]
            else:
                cells += [f"{r.diff:.3g} [{r.low:.3g}, {r.high:.3g}]", f"**{r.verdict}**"]
        lines.append(f"| {first.claim} | “{first.quote}” ({first.section}) | {first.env} | {first.statistic} | "
                     f"{first.expect} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
