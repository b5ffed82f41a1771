"""The comparative sentences of the thesis as data, each judged by experiments/judge.py on a figure's runs.

A claim quotes the thesis (its section), names the figures whose runs test it and the envs, and lists its
comparisons: pairs (A, B) of label patterns (regular expressions over experiments/reproduce.py's variant labels;
B may be a constant). A pattern that matches several configs is a group, averaged within each seed before the
comparison (`judge.group_scores`). Each pair is judged in every env of the claim (or once across the envs, on
normalised scores, for a sentence about the tasks "in general"), and the claim's verdict is the intersection of
its parts ("each", "all", "any": every part must hold; `judge.all_of`), or a quorum for "almost all".

Directions: ">" / "<" A above / below B; "≈" within ±margin (TOST); "≠" differs; "≥" not below B by more than
the margin ("performs well" against a baseline); "?" no direction stated (numbers only, no verdict).

Statistics, per seed, in the claim's window (judge.FINAL: the last 10 % of the budget; judge.EARLY: the first 20 %):
  return         mean episode return
  spread         |return − the config's mean over seeds| (Levene's deviation: less variance across seeds)
  rise           return in the window minus return in the window of equal width before it (a rising curve)
  metric:NAME    the updates.csv metric NAME over the env steps of the window
  nonmax_weight  the mean possibility weight of every member but the most possible one, over the window

One report (one figure's claims.md) is one Holm family per test: every part that is a hypothesis is judged by the
t test and by the sign-flip test, each corrected with all the others; a claim is decided where both tests decide
it alike, and fragile where only one does (`judge.claim_verdicts`). Each claim records the reading it takes where
the sentence is ambiguous.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from possjax.experiments import judge
from possjax.experiments.thesis import CARTPOLE_SOLVED, CONTINUOUS, DISCRETE

# Where the thesis's published PyTorch code differs from its prose (possjax follows the prose; docs/guides/thesis-code.md).
CODE_MV_LOSS = "thesis code: the MV-PDQN \"KL\" loss is (μ−y)² + σ², the target variance unused (possjax: the KL of Alg. 1)"
CODE_CONSERVATIVE = "thesis code: conservative target min_j max_a Q_j⁻ (possjax: max_a min_j, §4.1.2)"
CODE_EMA = ("thesis code: EMA update drops the prior (ℓ_i / max_j p_j ℓ_j), caps at 1 and floors every weight at 0.001 "
            "(possjax: max(α p_old, p ℓ / max p ℓ), §4.2, no floor)")
CODE_MODEL_BASED = ("thesis code: model-based agents update every env step and use the imagined target with "
                    "probability 0.1, soft update once per episode (possjax: train every 10, plan every 50, §6.3)")
CODE_CUBE = "thesis code: neighbours drawn from the cube [−ε, ε]^d (possjax: the Euclidean ε-ball)"
CODE_SPARSE_LL = ("thesis code: SparseLunarLander pays +1 while still awake (crash, out of bounds) and −1 at rest, "
                  "no step limit (possjax: +1 at rest, −1 otherwise, 1000-step limit)")

WINDOWS = {"final": judge.FINAL, "early": judge.EARLY}


@dataclasses.dataclass(frozen=True)
class Claim:
    id: str
    figures: tuple[str, ...]  # reproduce figures whose runs evaluate it
    section: str
    quote: str
    envs: tuple[str, ...]
    pairs: tuple[tuple[str, str | float], ...]  # (A, B): label regexes, B possibly a constant
    expect: str
    statistic: str = "return"
    window: str = "final"
    across: bool = False  # one comparison per pair across the envs, on per-env normalised scores
    each_config: bool = False  # split A into its configs, one comparison each
    quorum: float = 1.0  # fraction of the parts that must hold (1: all of them)
    margin: float = 0.1  # "≈" / "≥": δ as this fraction of the larger |group mean| (across envs: judge.ACROSS_MARGIN)
    margin_of_return: bool = False  # δ as `margin` × |A's return| in the window (for statistics near 0, e.g. rise)
    reading: str = ""
    code_note: str = ""


ENS, DQN, MEV, PDQN = r"^ens ", r"^DQN$", r"^MV-PDQN mev$", r"^MV-PDQN"
LOGVAR25, LOGVAR50 = r"^MV-PDQN logvar b=0\.25$", r"^MV-PDQN logvar b=0\.5$"
BAYES, EMA, NO_UPDATE, UPDATED = r"^ens \S+ bayes ", r"^ens \S+ ema ", r"^ens \S+ none ", r"^ens \S+ (bayes|ema) "
CONSERVATIVE, INDEPENDENT = r"^ens conservative ", r"^ens independent "
ZEROSTEP, ONESTEP, DDPG = r"^zerostep (gaussian|quantile)$", r"^onestep ", r"^DDPG$"
SINGLE = (DQN, MEV, LOGVAR25, LOGVAR50)

CLAIMS: tuple[Claim, ...] = (
    # --- §6.3 ---
    Claim("cartpole_converges_in_1000", ("fig7_1", "fig7_2"), "§6.3",
          "CartPole-v1 is only tested for 1000 [episodes] as almost all agents were able to converge to an optimum "
          "policy in that time", ("cartpole",), ((r".", CARTPOLE_SOLVED),), ">", each_config=True, quorum=0.8,
          reading="converged: the final return above CartPole-v1's solved threshold of 475; almost all: at least "
                  "80 % of the figure's configs"),
    # --- §7.1, Figure 7.1 ---
    Claim("mev_best_deterministic", ("fig7_1",), "§7.1",
          "In the three deterministic environments […] the max-expected action performs the best—except in CartPole-v1",
          ("lunar_lander", "sparse_lunar_lander"), tuple((MEV, other) for other in (DQN, LOGVAR25, LOGVAR50)), ">",
          reading="the best: above each of the other three agents of the figure, in each of the two envs",
          code_note=CODE_MV_LOSS),
    Claim("mev_beats_logvar", ("fig7_1",), "§7.1", "the log-weighted exploration performs worse than max-expected",
          ("cartpole", "lunar_lander", "sparse_lunar_lander"), ((MEV, LOGVAR25), (MEV, LOGVAR50)), ">",
          reading="the deterministic envs the paragraph is about; each β on its own", code_note=CODE_MV_LOSS),
    Claim("cartpole_greedy_better", ("fig7_1",), "§7.1",
          "The underperformance in CartPole […] whereas a greedy algorithm performs better",
          ("cartpole",), ((DQN, MEV),), ">", reading="the greedy algorithm: DQN; the underperformer: max-expected",
          code_note=CODE_MV_LOSS),
    Claim("stochastic_all_comparable", ("fig7_1",), "§7.1", "In Stochastic CartPole, all 4-algorithms have comparable "
          "performance", ("stochastic_cartpole",),
          tuple((a, b) for i, a in enumerate(SINGLE) for b in SINGLE[i + 1:]), "≈",
          reading="comparable: every pair within 10 % of the larger mean", code_note=CODE_MV_LOSS),
    Claim("dqn_beats_possibilistic_stochastic", ("fig7_1",), "§7.1",
          "but DQN clearly performs better than the possibilistic variants", ("stochastic_cartpole",),
          ((DQN, MEV), (DQN, LOGVAR25), (DQN, LOGVAR50)), ">", reading="above each of the three variants",
          code_note=CODE_MV_LOSS),
    # --- §7.2, Figure 7.2 / B.1 ---
    Claim("ensemble_lower_seed_variance", ("fig7_2",), "§7.2",
          "the ensemble approach has less variance in cumulative rewards compared to the single-network methods in all "
          "environments", DISCRETE, ((ENS, DQN),), "<", statistic="spread",
          reading="variance across seeds of the final return (not within a curve); the ensemble approach: the twelve "
                  "variants as one group; single-network: DQN, the figure's one; in each env"),
    Claim("ensemble_slower_learning", ("fig7_2",), "§7.2", "At the same time, they exhibit slower learning curves",
          DISCRETE, ((ENS, DQN),), "<", window="early", across=True,
          reading="slower: a lower return in the first 20 % of the budget; a statement about the ensembles as a "
                  "whole, judged across the four envs"),
    Claim("ensemble_beats_single_sparse_ll", ("fig7_2",), "§7.2",
          "in the sparse environment of Sparse Lunar Lander, […] the ensemble drastically outperforms the single-network "
          "methods", ("sparse_lunar_lander",), ((ENS, DQN),), ">", code_note=CODE_SPARSE_LL),
    Claim("ensemble_better_asymptote_overall", ("fig7_2",), "§7.2",
          "Overall, the ensemble methods demonstrate slightly better asymptotic performance", DISCRETE, ((ENS, DQN),),
          ">", across=True, reading="asymptotic: the final window; overall: across the four envs"),
    Claim("ensemble_better_asymptote", ("fig7_2",), "§7.2",
          "This trend is especially clear in Lunar Lander and Stochastic CartPole, where ensemble methods outperform "
          "single-network approaches", ("lunar_lander", "stochastic_cartpole"), ((ENS, DQN),), ">"),
    Claim("ensemble_curves_still_rise", ("fig7_2",), "§7.2",
          "even after 5000 episodes, the curves continue to trend upward […] and show continued improvement, while the "
          "single-network curves plateau", ("lunar_lander", "stochastic_cartpole"), ((ENS, 0.0),), ">",
          statistic="rise", reading="trend upward: the return in the last 10 % of the budget above that in the 10 % "
                                    "before it"),
    Claim("single_network_plateaus", ("fig7_2",), "§7.2", "while the single-network curves plateau",
          ("lunar_lander", "stochastic_cartpole"), ((DQN, 0.0),), "≈", statistic="rise", margin=0.05,
          margin_of_return=True,
          reading="plateau: the return in the last 10 % of the budget within 5 % of its own level of that in the "
                  "10 % before it"),
    Claim("update_beats_none", ("fig7_2",), "§7.2",
          "in CartPole and Lunar Lander, any update method performs better than no update",
          ("cartpole", "lunar_lander"), ((BAYES, NO_UPDATE), (EMA, NO_UPDATE)), ">",
          reading="any: Bayes and EMA each (four configs each: both targets, both action rules), in each env",
          code_note=CODE_EMA),
    Claim("update_reduces_disagreement", ("fig7_2",), "§7.2",
          "in CartPole it quickly isolates the strongest network, reducing ensemble disagreement",
          ("cartpole",), ((BAYES, NO_UPDATE), (EMA, NO_UPDATE)), "<", statistic="metric:disagreement", window="early",
          reading="quickly: disagreement over the first 20 % of the budget; each update method", code_note=CODE_EMA),
    Claim("ema_edge_lunar_lander", ("fig7_2",), "§7.2",
          "in LunarLander the EMA's smoother weighting gives a slight performance edge",
          ("lunar_lander",), ((EMA, BAYES),), ">", code_note=CODE_EMA),
    Claim("update_effect_small_elsewhere", ("fig7_2",), "§7.2",
          "In the other tasks, possibility updates have less pronounced effects",
          ("stochastic_cartpole", "sparse_lunar_lander"), ((BAYES, NO_UPDATE), (EMA, NO_UPDATE)), "≈",
          reading="less pronounced: each update method within 10 % of no update, in each of the two other envs",
          code_note=CODE_EMA),
    Claim("weights_collapse", ("fig7_2", "figB2"), "§7.2, Fig. B.2",
          "The quick filtering of the possibilities […] only one single network remains possible whereas the "
          "possibilities of the remaining networks quickly tend to 0", DISCRETE, ((BAYES, 0.05), (EMA, 0.05)), "<",
          statistic="nonmax_weight", window="early",
          reading="tend to 0: the mean weight of the members other than the most possible below 0.05; quickly: over "
                  "the first 20 % of the budget; each update method", code_note=CODE_EMA),
    Claim("target_no_consistent_difference", ("fig7_2",), "§7.2",
          "The choice of Bellman target (conservative vs. Independent) methods does not seem to have a massive "
          "consistent difference in performance", DISCRETE, ((CONSERVATIVE, INDEPENDENT),), "≈", across=True,
          reading="a statement across the envs: the mean normalised difference within a tenth of each env's range",
          code_note=CODE_CONSERVATIVE),
    Claim("independent_better_cartpole", ("fig7_2",), "§7.2",
          "In CartPole, […] the independent, unstable yet greedy optimistic method seems to perform slightly better",
          ("cartpole",), ((INDEPENDENT, CONSERVATIVE),), ">", code_note=CODE_CONSERVATIVE),
    Claim("conservative_better_harder", ("fig7_2",), "§7.2",
          "whereas in more challenging environments the robustness offered by the conservative update seems to perform "
          "slightly better", ("lunar_lander", "sparse_lunar_lander"), ((CONSERVATIVE, INDEPENDENT),), ">",
          reading="the more challenging envs: the two LunarLanders (the sentence names none; its next one leaves "
                  "\"the other two\", which with CartPole would make five envs)", code_note=CODE_CONSERVATIVE),
    Claim("target_same_stochastic", ("fig7_2",), "§7.2", "In the other two environments, there is no substantial "
          "difference", ("stochastic_cartpole",), ((CONSERVATIVE, INDEPENDENT),), "≈",
          reading="the env left after CartPole and the two LunarLanders", code_note=CODE_CONSERVATIVE),
    Claim("action_rule_little_difference", ("fig7_2",), "§7.2",
          "Both action selection methods seem to perform very similarly", DISCRETE, ((r" mev$", r" vote$"),), "≈",
          reading="in each env, within 10 %"),
    # --- §4.1.2, §4.2 and Appendix B ---
    Claim("conservative_quicker_convergence", ("figB3",), "§4.1.2, Fig. B.3",
          "B demonstrates empirically that conservative update can lead to quicker convergence within the ensemble",
          ("cartpole",), ((CONSERVATIVE, INDEPENDENT),), "<", statistic="metric:disagreement", window="early",
          reading="convergence within the ensemble: its disagreement; quicker: lower over the first 20 % of the budget",
          code_note=CODE_CONSERVATIVE),
    Claim("ema_slower_possibility_reduction", ("figB2",), "§4.2, Fig. B.2",
          "The slower reduction in the average possibility for Bayes with EMA", ("cartpole",), ((EMA, BAYES),), ">",
          statistic="metric:weight_mean", window="early",
          reading="slower reduction: a higher average possibility over the first 20 % of the budget",
          code_note=CODE_EMA),
    Claim("atomic_policy_depends_on_sigma", ("figB5",), "App. B, Fig. B.5",
          "we highlight the sensitivity of the converges policy to the Gaussian-kernel similarity parameter σ",
          ("two_state",), ((r"sigma=3\.0$", r"sigma=0\.1$"),), "≠", statistic="metric:greedy_action_0",
          reading="the converged policy: the greedy action in state 0 over the last 10 % of the budget; "
                  "sensitivity: the two extreme widths differ"),
    # --- §7.3, Figure 7.3, B.6 ---
    Claim("zerostep_below_ddpg", ("fig7_3",), "§7.3, Ch. 8",
          "In general, the possibilistic model based approaches underperform the DDPG baselines",
          ("hopper", "walker2d", "sparse_walker2d"), ((ZEROSTEP, DDPG),), "<", across=True,
          reading="in general: across the envs, leaving out SparseHopper, where the same section says zero-step "
                  "\"performs well\" (zerostep_good_sparse_hopper)", code_note=CODE_MODEL_BASED),
    Claim("onestep_below_ddpg", ("fig7_3",), "§7.3, Ch. 8",
          "In general, the possibilistic model based approaches underperform the DDPG baselines", CONTINUOUS,
          ((ONESTEP, DDPG),), "<", across=True,
          reading="in general: across the four envs (Ch. 8: \"both underperformed the DDPG baseline\")",
          code_note=CODE_MODEL_BASED),
    Claim("zerostep_good_sparse_hopper", ("fig7_3",), "§7.3", "The figure 7.3 uses ε = 0.01, and it performs well for "
          "Sparse Hopper", ("sparse_hopper",), ((ZEROSTEP, DDPG),), "≥",
          reading="performs well: not below DDPG by more than 10 % (non-inferiority)", code_note=CODE_MODEL_BASED),
    Claim("model_based_higher_variance", ("fig7_3",), "§7.3",
          "the higher variance in the performance of model based approaches", CONTINUOUS,
          ((ZEROSTEP, DDPG), (ONESTEP, DDPG)), ">", statistic="spread", across=True,
          reading="variance across seeds of the final return; across the four envs; zero-step and one-step each",
          code_note=CODE_MODEL_BASED),
    Claim("gaussian_beats_quantile_hopper", ("fig7_3",), "§7.3",
          "In Hopper, the Gaussian sampling seems to outperform Uniform sampling", ("hopper",),
          ((r"^zerostep gaussian$", r"^zerostep quantile$"), (r"^onestep gaussian$", r"^onestep quantile$")), ">",
          reading="for zero-step and one-step each", code_note=CODE_MODEL_BASED),
    Claim("gaussian_quantile_same_walker", ("fig7_3",), "§7.3",
          "there is no difference for performance in Walker2d", ("walker2d",),
          ((r"^zerostep gaussian$", r"^zerostep quantile$"), (r"^onestep gaussian$", r"^onestep quantile$")), "≈",
          reading="for zero-step and one-step each, within 10 %", code_note=CODE_MODEL_BASED),
    Claim("gaussian_quantile_no_consistent_difference", ("fig7_3",), "§7.3",
          "the performance of Gaussian and Uniform do not have consistent difference in performance", CONTINUOUS,
          ((r" gaussian$", r" quantile$"),), "≈", across=True,
          reading="across the four envs, both model-based methods pooled", code_note=CODE_MODEL_BASED),
    Claim("small_radius_better", ("figB6",), "§7.3, Fig. B.6",
          "ε = 0.01 significantly overperforms ε = 0.05", ("hopper", "sparse_hopper"),
          ((r"^zerostep gaussian$", r"eps=0\.05$"),), ">", reading="in each of the two envs", code_note=CODE_CUBE),
    # --- Chapter 8 and the abstract (runs of Figures 7.1 and 7.2) ---
    Claim("ensembles_beat_pdqn_and_dqn", ("conclusions",), "Ch. 8", "The ensemble approaches exhibited […] better "
          "asymptotic performance compared to standard DQN and the previously proposed Possibilistic DQN", DISCRETE,
          ((ENS, DQN), (ENS, MEV)), ">", across=True,
          reading="across the four discrete envs; Possibilistic DQN: its max-expected variant"),
    Claim("ensembles_vary_less", ("conclusions",), "Ch. 8", "The ensemble approaches exhibited lower variance […] "
          "compared to standard DQN and the previously proposed Possibilistic DQN", DISCRETE,
          ((ENS, DQN), (ENS, MEV)), "<", statistic="spread", across=True,
          reading="variance across seeds of the final return; across the four discrete envs"),
    Claim("weighting_beats_unweighted_and_dqn", ("conclusions",), "Abstract, Ch. 8",
          "The ensemble possibilistic approach outperforms standard non-weighted ensembles and DQN", DISCRETE,
          ((UPDATED, NO_UPDATE), (UPDATED, DQN)), ">", across=True,
          reading="the possibilistic approach: the eight ensembles with a possibility update; non-weighted: the four "
                  "without; across the four discrete envs", code_note=CODE_EMA),
    # --- Beyond the thesis: Chapter 8's future work, as the hypothesis that each idea helps ---
    Claim("mv_ensemble_beats_pdqn", ("beyond_uncertainty",), "Ch. 8",
          "maintaining an ensemble of mean–variance networks could be beneficial", ("stochastic_cartpole",),
          ((r"^mv-ens$", MEV),), ">"),
    Claim("mv_ensemble_beats_ensemble", ("beyond_uncertainty",), "Ch. 8",
          "maintaining an ensemble of mean–variance networks could be beneficial", ("stochastic_cartpole",),
          ((r"^mv-ens$", r"^ens conservative ema mev$"),), ">"),
    Claim("count_variance_helps_pdqn", ("beyond_uncertainty",), "Ch. 8",
          "scaling the variance according to the visitation count […] tighter and more realistic uncertainty bounds",
          ("stochastic_cartpole",), ((r"^MV-PDQN mev count$", MEV),), ">"),
    Claim("count_variance_helps_mv_ensemble", ("beyond_uncertainty",), "Ch. 8",
          "scaling the variance according to the visitation count […] tighter and more realistic uncertainty bounds",
          ("stochastic_cartpole",), ((r"^mv-ens count$", r"^mv-ens$"),), ">"),
    Claim("mev_sup_vs_mev", ("beyond_mev",), "§3.2.3 (Lemma 1)",
          "the maximum expected value (possjax: q*·π(q*), where the thesis ranks by the maximiser q*)",
          ("lunar_lander",), ((r"^MV-PDQN mev_sup$", MEV),), "?"),
    Claim("mev_sup_relative_vs_mev", ("beyond_mev",), "§3.2.3 (Lemma 1)",
          "the maximum expected value, measured from a baseline b(s) = min_a μ(s, a) (shift-invariant)",
          ("lunar_lander",), ((r"^MV-PDQN mev_sup_relative$", MEV),), "?"),
    Claim("resampling_costs_no_return", ("beyond_resample",), "Ch. 8",
          "since many networks become impossible, dynamically resizing the ensemble could improve computational "
          "performance", ("cartpole",), ((r" resample$", r"^ens conservative ema mev$"),), "≈",
          reading="at no cost in return: within 10 %"),
)


def for_figure(figure: str) -> list[Claim]:
    return [c for c in CLAIMS if figure in c.figures]


# --- per-seed statistics ------------------------------------------------------------------------------------


def as_config(run) -> judge.Config:
    """A reproduce.RunData as the judge sees it: returns, episode ends and its update schedule."""
    return judge.Config(run.label, run.returns, run.episode_ends, run.warmup_steps, run.steps_per_update)


def window_steps(run, window: judge.Window) -> list[tuple[float, float]]:
    """Per seed: the env steps (begin, end] the window's episodes span."""
    spans = []
    for ends in run.episode_ends:
        part = window.episodes(len(ends))
        begin = float(ends[part.start - 1]) if part.start > 0 else 0.0
        spans.append((begin, float(ends[part.stop - 1]) if part.stop > part.start else begin))
    return spans


def update_rows(run, window: judge.Window, column) -> np.ndarray:
    """Per seed: `column(rows)` (per updates.csv row) averaged over the rows logged in the window's env steps.
    A row averages its chunk, logged at the chunk's last step: the rows whose chunk ends inside the window."""
    seeds = run.updates["seed"].astype(int) if run.updates else np.zeros(0, int)
    values = column(run.updates) if run.updates else np.zeros(0)
    out = []
    for s, (begin, end) in enumerate(window_steps(run, window)):
        mine = (seeds == s) & (run.updates["step"] > begin) & (run.updates["step"] <= end) if run.updates else seeds
        if run.updates and not mine.any():  # a window shorter than a chunk: the chunk it ends in
            later = (seeds == s) & (run.updates["step"] >= end)
            mine = later & (run.updates["step"] == run.updates["step"][later].min()) if later.any() else later
        out.append(float(np.mean(values[mine])) if np.any(mine) else math.nan)
    return np.array(out)


def nonmax_weight(updates: dict) -> np.ndarray:
    cols = sorted((c for c in updates if re.fullmatch(r"weight_\d+", c)), key=lambda c: int(c.split("_")[1]))
    if not cols:
        raise ValueError("updates.csv has no weight_<i> columns (not an ensemble)")
    w = np.sort(np.stack([updates[c] for c in cols], axis=1), axis=1)
    return w[:, :-1].mean(axis=1)


def rise(config: judge.Config, window: judge.Window) -> np.ndarray:
    """Per seed: the mean return in the window minus that in the as many episodes just before it."""
    out = []
    for r in config.returns:
        now = window.episodes(len(r))
        before = slice(max(0, now.start - (now.stop - now.start)), now.start)
        out.append(np.mean(r[now]) - np.mean(r[before]) if before.stop > before.start else math.nan)
    return np.array(out)


def per_seed(run, statistic: str, window: judge.Window) -> np.ndarray:
    """One run's per-seed value of `statistic` in `window`."""
    config = as_config(run)
    if statistic == "return":
        return judge.window_means(config, window)
    if statistic == "spread":
        return judge.levene_deviation(judge.window_means(config, window))
    if statistic == "rise":
        return rise(config, window)
    if statistic.startswith("metric:"):
        name = statistic.split(":", 1)[1]
        return update_rows(run, window, lambda rows: rows[name])
    if statistic == "nonmax_weight":
        return update_rows(run, window, nonmax_weight)
    raise ValueError(f"unknown statistic {statistic!r}")


def group(runs, statistic: str, window: judge.Window) -> tuple[np.ndarray, str]:
    """Per seed: the group's mean over its configs, and why it is not measurable in the window ("" if it is)."""
    values = np.array([per_seed(r, statistic, window) for r in runs])
    reasons = [x for r in runs if (x := judge.not_measurable(as_config(r), window))]
    return values.mean(axis=0), "; ".join(dict.fromkeys(reasons))


# --- judging one claim --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Part:
    """One comparison of a claim: an env (or "across envs") and its two groups, with the judge's verdict."""

    claim: str
    env: str
    a: str
    b: str
    verdict: judge.Verdict
    envs: tuple[str, ...] = ()  # across envs: the envs it covers (those of the claim's that have runs)


@dataclasses.dataclass(frozen=True)
class Result:
    claim: Claim
    verdict: str  # both tests together: judge.SUPPORTED, ..., judge.FRAGILE; "not run" when no part could be formed
    parts: tuple[Part, ...]
    verdict_t: str = ""  # the claim's verdict under the t test alone
    verdict_flip: str = ""  # under the sign-flip test alone


def matching(runs, pattern: str) -> list:
    return [r for r in runs if re.search(pattern, r.label)]


def split_pairs(claim: Claim, runs) -> list[tuple[str, str | float]]:
    """The claim's pairs, A split into its configs (exact label patterns) when `each_config`."""
    if not claim.each_config:
        return list(claim.pairs)
    labels = list(dict.fromkeys(r.label for r in runs))
    return [(f"^{re.escape(label)}$", b) for a, b in claim.pairs for label in labels if re.search(a, label)]


def margin_for(claim: Claim, a_runs, a: np.ndarray, b: np.ndarray | float, window: judge.Window) -> float:
    if claim.expect not in ("≈", "≠", "≥"):
        return math.nan
    if claim.margin_of_return:
        level = np.mean([judge.window_means(as_config(r), window) for r in a_runs])
        return claim.margin * max(abs(float(level)), 1.0)
    return judge.relative_margin(a, b, claim.margin)


def pending_parts(claim: Claim, runs) -> list[Part]:
    """The claim's comparisons on `runs`, not yet judged (`judge.judge` decides them, as one report)."""
    window = WINDOWS[claim.window]
    parts = []
    envs = [e for e in claim.envs if any(r.env == e for r in runs)]
    for a_pattern, b_pattern in split_pairs(claim, runs):
        name = f"{claim.id}: {a_pattern} vs {b_pattern}"
        constant = not isinstance(b_pattern, str)
        groups = {}
        for env in envs:
            mine = [r for r in runs if r.env == env]
            a_runs, b_runs = matching(mine, a_pattern), [] if constant else matching(mine, b_pattern)
            if a_runs and (constant or b_runs):
                groups[env] = (a_runs, b_runs)
        if not groups or (claim.across and len(groups) < len(envs)):
            continue  # not run (here): no part
        if claim.across:
            scores = {env: [group(g, claim.statistic, window) for g in pair] for env, pair in groups.items()}
            reason = "; ".join(f"{env}: {r}" for env, pair in scores.items() for _, r in pair if r)
            every = {env: np.concatenate([per_seed(r, claim.statistic, window) for r in
                                          (r for r in runs if r.env == env)]) for env in groups}
            verdict = judge.across_envs(name, {e: s[0][0] for e, s in scores.items()},
                                        {e: s[1][0] for e, s in scores.items()}, claim.expect,
                                        judge.reference_ranges({e: [v] for e, v in every.items()}),
                                        f"{window.describe()}; {claim.reading}".strip("; "), reason)
            parts.append(Part(claim.id, "across envs", a_pattern, str(b_pattern), verdict, tuple(groups)))
            continue
        for env, (a_runs, b_runs) in groups.items():
            a, reason_a = group(a_runs, claim.statistic, window)
            b, reason_b = (float(b_pattern), "") if constant else group(b_runs, claim.statistic, window)
            verdict = judge.compare(name, a, b, claim.expect, margin_for(claim, a_runs, a, b, window),
                                    f"{window.describe()}; {claim.reading}".strip("; "),
                                    "; ".join(r for r in (reason_a, reason_b) if r))
            parts.append(Part(claim.id, env, a_pattern, str(b_pattern), verdict))
    return parts


def evaluate_all(claims: list[Claim], runs) -> list[Result]:
    """Every claim judged on `runs` (reproduce.RunData), all their parts one Holm family per test."""
    return judge_parts(claims, {c.id: pending_parts(c, runs) for c in claims})


def judge_parts(claims: list[Claim], pending: dict[str, list[Part]]) -> list[Result]:
    """The claims' pending parts (claim id -> its parts, in order) judged as one report, and each claim's verdict
    under each test and both together."""
    flat = [p for c in claims for p in pending[c.id]]
    judged = iter(judge.judge([p.verdict for p in flat]))
    results = []
    for c in claims:
        parts = tuple(dataclasses.replace(p, verdict=next(judged)) for p in pending[c.id])
        if not parts:
            results.append(Result(c, "not run", (), "not run", "not run"))
        elif c.expect == "?":
            results.append(Result(c, judge.REPORTED, parts, judge.REPORTED, judge.REPORTED))
        else:
            verdict_t, verdict_flip, verdict = judge.claim_verdicts([p.verdict for p in parts], c.quorum)
            results.append(Result(c, verdict, parts, verdict_t, verdict_flip))
    return results


# --- reports ------------------------------------------------------------------------------------------------


VERDICTS = (judge.SUPPORTED, judge.CONTRADICTED, judge.FRAGILE, judge.INCONCLUSIVE, judge.NOT_MEASURABLE,
            judge.REPORTED, "not run")


def counts(results: list[Result]) -> dict[str, int]:
    return {v: n for v in VERDICTS if (n := sum(r.verdict == v for r in results))}


def _number(x: float) -> str:
    return "–" if not np.isfinite(x) else f"{x:.3g}"


def _p_text(p: float, bounds: tuple) -> str:
    if bounds:
        return f"{_number(p) + ' ' if np.isfinite(p) else ''}∈ [{_number(bounds[0])}, {_number(bounds[1])}]"
    return _number(p)


def tests_text(verdict_t: str, verdict_flip: str) -> str:
    """Which test decided what: "both" where they agree, else each test's verdict."""
    if verdict_t == verdict_flip:
        return "both"
    return f"t {verdict_t}, sign-flip {verdict_flip}"


def mde_text(v: judge.Verdict) -> str:
    """The minimum detectable effect of a judged comparison, in the terms of its direction."""
    if not np.isfinite(v.mde):
        return "–"
    if v.expect == "≈":
        return f"δ ≥ {_number(v.mde)}"
    if v.expect == "≥":
        return f"−δ + {_number(v.mde)}"
    return f"±{_number(v.mde)}"


def part_row(p: Part) -> str:
    v = p.verdict
    ci = f"{_number(v.diff)} [{_number(v.low)}, {_number(v.high)}]" if np.isfinite(v.diff) else "–"
    margin = f" (δ={_number(v.margin)})" if np.isfinite(v.margin) else ""
    poi = f"; P(A>B) {v.poi:.2f} [{v.poi_low:.2f}, {v.poi_high:.2f}]" if np.isfinite(v.poi) else ""
    t_mean = (f"; the tests' mean d {_number(v.mean_d)}" if p.env == "across envs" and np.isfinite(v.mean_d)
              and abs(v.mean_d - v.diff) > 1e-12 else "")
    hypothesis = np.isfinite(v.p) or bool(v.p_bounds)
    t_text = f"{_p_text(v.p, v.p_bounds)} / {_p_text(v.p_adj, v.p_adj_bounds)}" if hypothesis else "–"
    flip_text = "–"
    if np.isfinite(v.p_flip) or v.p_flip_bounds:
        flip_text = f"{_p_text(v.p_flip, v.p_flip_bounds)} / {_p_text(v.p_flip_adj, v.p_flip_adj_bounds)}"
        if not v.flip_reachable:
            flip_text += f" (cannot reject here: its smallest p is {_number(v.flip_floor)})"
    verdict = v.verdict
    if v.verdict_t:
        verdict = f"{'**' + v.verdict + '**' if v.verdict == judge.FRAGILE else v.verdict}: " \
                  f"{tests_text(v.verdict_t, v.verdict_flip)}"
    method = v.flip_method if v.flip_method.startswith("Monte Carlo") else ""
    why = "; ".join(x for x in (v.reason, v.note, method and f"sign-flip p: {method}") if x)
    a, b = p.a.replace("|", "\\|"), p.b.replace("|", "\\|")
    return (f"| {p.env} | `{a}` | `{b}` | {v.expect} | {_number(v.mean_a)} | {_number(v.mean_b)} | {ci}{margin}{poi}"
            f"{t_mean} | {v.n} | {t_text} | {flip_text} | {mde_text(v)} | {verdict} | {why} |")


def summary_table(results: list[Result]) -> str:
    lines = ["| claim | thesis (section) | statistic, window | verdict | t test | sign-flip | parts |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        c = r.claim
        tally = ", ".join(f"{n} {v}" for v, n in counts_of_parts(r).items())
        where = "across envs" if c.across else ", ".join(c.envs)
        lines.append(f"| [{c.id}](#{c.id}) | “{c.quote}” ({c.section}) | {c.statistic}, {c.window}; "
                     f"{where} | **{r.verdict}** | {r.verdict_t or '–'} | {r.verdict_flip or '–'} | {tally or '–'} |")
    return "\n".join(lines) + "\n"


def counts_of_parts(result: Result) -> dict[str, int]:
    found = [p.verdict.verdict for p in result.parts]
    return {v: n for v in VERDICTS if (n := found.count(v))}


METHOD = (
    "Judge (experiments/judge.py): seeds paired across configs, a group's configs averaged within each seed, and two "
    "tests of every comparison on the per-seed differences A_i − B_i: the one-sample **t test**, and the exact paired "
    "permutation test that flips the sign of each difference (**sign-flip**; all 2^n sign patterns for n ≤ "
    f"{judge.SIGN_FLIP_EXACT_MAX}, else {judge.SIGN_FLIP_DRAWS:,} seeded random ones, p = (1 + hits) / (1 + draws)). "
    "Across envs, for \"<\" / \">\", the t test sees the mean of the paired normalised differences and the "
    "permutation test swaps the labels within pairs of the IQM difference. \"≈\" is two one-sided tests (TOST) on "
    "the differences shifted by ±δ, in both tests alike. Each test gets Holm's correction over every comparison of "
    f"this report (family-wise α = {judge.ALPHA}), as its own family. A comparison is **supported** or "
    "**contradicted** only where both tests reject after Holm and decide alike; where one test decides and the other "
    "does not, it is **fragile**; a claim's verdict is worked out under each test from its parts and combined the "
    "same way. Differences without variance give the t test no statistic: it does not apply there (p = 1), and the "
    "sign-flip test is exact. **MDE**: the effect the t test detects with "
    f"{judge.POWER * 100:.0f} % power at α/m, Holm's strictest threshold in the family (a p below it is rejected "
    "whatever the others), with df = n − 1 and s the sample SD of the differences: "
    f"±(t_{{1−α/(2m)}} + t_{{{judge.POWER:g}}}) · s/√n for \"<\", \">\", \"≠\"; for \"≥\" the one-sided "
    f"(t_{{1−α/m}} + t_{{{judge.POWER:g}}}) · s/√n above −δ; for \"≈\" the smallest margin δ that TOST establishes "
    f"with that power at a true difference of 0, (t_{{1−α/m}} + t_{{{1 - (1 - judge.POWER) / 2:g}}}) · s/√n. "
    "With n pairs the sign-flip test cannot give a p below 2^(1−n) two-sided (2^−n one-sided); where Holm could "
    "not reject a comparison even with every sign-flip p of the family at that floor, its sign-flip cell says so. "
    f"**not measurable** where an agent had made fewer than {judge.MIN_UPDATES} updates by the window's end (or, for "
    "the final window, the window reaches into the warm-up); a claim with several parts holds only where every part "
    "does. p: raw / Holm-adjusted; ∈ [low, high]: a p known only within bounds.")


def family_notes(results: list[Result]) -> list[str]:
    """What the sign-flip test can reach in this family: per number of pairs, its smallest p against α/m."""
    judged = [p.verdict for r in results for p in r.parts if np.isfinite(p.verdict.alpha_first)]
    if not judged:
        return []
    m, alpha_first = len(judged), judged[0].alpha_first
    lines = []
    for n, floor in sorted({(v.n, v.flip_floor) for v in judged}):
        mine = [v for v in judged if (v.n, v.flip_floor) == (n, floor)]
        blocked = sum(not v.flip_reachable for v in mine)
        what = ("the sign-flip test can reject none of them, whatever their data" if blocked == len(mine)
                else f"the sign-flip test cannot reject {blocked} of them, whatever their data" if blocked
                else "Holm's thresholds are within its reach")
        lines.append(f"{len(mine)} comparison(s) of n = {n} pairs whose smallest sign-flip p is {_number(floor)}: "
                     f"{what}.")
    return [f"Sign-flip reach in this family (m = {m}, α/m = {judge.ALPHA}/{m} = {alpha_first:.3g}): "
            + " ".join(lines), ""]


def pairing_note(pairing: dict[str, float] | None) -> list[str]:
    """The measured correlation across seeds of two configs' per-seed final returns, per env."""
    if not pairing:
        return []
    shown = ", ".join(f"{env} {rho:+.2f}" for env, rho in pairing.items() if np.isfinite(rho))
    if not shown:
        return []
    return [f"Pairing: the mean over pairs of configs of the correlation across seeds of their per-seed final "
            f"returns (table.csv), per env: {shown}. Pairing seeds narrows a difference's spread only in proportion "
            "to that correlation (Var(A − B) = Var A + Var B − 2ρ SD_A SD_B); near 0, the paired tests are as "
            "wide as unpaired ones.", ""]


def markdown(results: list[Result], pairing: dict[str, float] | None = None) -> str:
    if not results:
        return "No comparative sentence of the thesis is evaluated on this figure's runs.\n"
    lines = [", ".join(f"{n} {v}" for v, n in counts(results).items()) + ".", "", METHOD, "",
             *family_notes(results), *pairing_note(pairing), summary_table(results)]
    for r in results:
        c = r.claim
        tests = (f" (t test: {r.verdict_t}; sign-flip: {r.verdict_flip})"
                 if r.verdict_t and r.verdict_t != "not run" and r.verdict != judge.REPORTED else "")
        lines += [f"### {c.id}", "", f"“{c.quote}” ({c.section}). **{r.verdict}**{tests}.", ""]
        if c.reading:
            lines += [f"Reading: {c.reading}.", ""]
        if c.code_note:
            lines += [f"Where the thesis's code differs: {c.code_note}.", ""]
        if r.parts:
            lines += ["| env | A | B | expect | A | B | A − B [95 % CI] | n | t test: p / Holm | sign-flip: p / Holm "
                      "| MDE at α/m | verdict: by which test | why |",
                      "|---|---|---|---|---|---|---|---|---|---|---|---|---|", *map(part_row, r.parts), ""]
    return "\n".join(lines)


def side_by_side(results: dict[str, list[Result]]) -> str:
    """The same claims judged on each protocol's runs (keys: protocol names, e.g. paper and thesis_code)."""
    protocols = list(results)
    rows: dict[str, dict[str, Result]] = {}
    for protocol, found in results.items():
        for r in found:
            rows.setdefault(r.claim.id, {})[protocol] = r
    if not rows:
        return "No comparative sentence of the thesis is evaluated on this figure's runs.\n"
    head = "| claim | thesis (section) | " + " | ".join(f"{p}: verdict | {p}: parts" for p in protocols) + " |"
    lines = [f"The thesis's claims judged on the runs of each protocol ({', '.join(protocols)}); each protocol is its "
             "own Holm family (claims.md of each figure folder has the numbers).", "", head,
             "|" + "---|" * (2 + 2 * len(protocols))]
    for by_protocol in rows.values():
        claim = next(iter(by_protocol.values())).claim
        cells = []
        for p in protocols:
            r = by_protocol.get(p)
            cells += ["not run", "–"] if r is None else [f"**{r.verdict}**", ", ".join(
                f"{n} {v}" for v, n in counts_of_parts(r).items()) or "–"]
        lines.append(f"| {claim.id} | “{claim.quote}” ({claim.section}) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
