"""The comparative sentences of the thesis as data, each judged by experiments/judge.py on a figure's runs.

A claim quotes the thesis (its section), names the figures whose runs test it and the envs, and lists its
comparisons: pairs (A, B) of label patterns (regular expressions over experiments/reproduce.py's variant labels;
B may be a constant). A pattern that matches several configs is a group, averaged within each seed before the
comparison (`judge.group_scores`). Each pair is judged in every env of the claim (or once across the envs, on
normalised scores, for a sentence about the tasks "in general"), and the claim's verdict is the intersection of
its parts ("each", "all", "any": every part must hold; `judge.all_of`), or a quorum for "almost all" (rounded
down) or "some" (at least one). A comparative sentence ("less pronounced than in …") is a difference of effects
(`Claim.versus`). A part is not measurable in an env at its floor (FLOORS, `floor_reasons`) or on runs shorter
than the sentence speaks of (`Claim.min_episodes`; `apply_rules`); an env the runs do not hold counts as an
undecided part (`judge_parts`).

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

# --- the env's floor ------------------------------------------------------------------------------------------
# An env's floor: what an agent that learned nothing ends at. Measured as the uniformly random policy's returns
# (uniform over the discrete actions, uniform in the action box), the first episode of each of FLOOR_EPISODES
# copies of the env as experiments.reproduce makes it (default options), keys split from PRNGKey(0):
# `measure_floor(env)`. The band is that distribution's FLOOR_QUANTILE: an env is at its floor in a figure folder
# where no config's final return (the mean over its seeds) is above the return that the random policy reaches in
# 95 % of its episodes (`at_floor`); there no agent separates from what no learning gives, and every comparison
# of returns in that env (return, spread, rise; across envs, any that includes it) is not measurable. The rule
# was fixed before the floors were measured; FLOORS holds the measured values, from
# `python -c "from possjax.experiments import claims; print(claims.measure_floors())"` on 2 cores, AMD EPYC,
# 2026-12-22.
FLOOR_EPISODES = 1000
FLOOR_QUANTILE = 0.95
FLOOR_STATISTICS = ("return", "spread", "rise")
FLOORS: dict[str, dict[str, float]] = {  # env -> the random policy's mean, SD and 95th percentile of its return
    "two_state": {"mean": 4.70, "sd": 2.61, "q95": 10.0},
    "cartpole": {"mean": 22.50, "sd": 11.78, "q95": 46.05},
    "stochastic_cartpole": {"mean": 22.7, "sd": 12.3, "q95": 49.0},
    "lunar_lander": {"mean": -169.9, "sd": 110.9, "q95": -39.63},
    "sparse_lunar_lander": {"mean": -7.10, "sd": 1.89, "q95": -4.703},
    "hopper": {"mean": 16.57, "sd": 14.60, "q95": 42.06},
    "sparse_hopper": {"mean": -3.886, "sd": 7.772, "q95": 5.813},
    "walker2d": {"mean": 1.558, "sd": 6.261, "q95": 11.90},
    "sparse_walker2d": {"mean": -18.60, "sd": 7.121, "q95": -10.08},
}
NOT_RUN = "not run"


def measure_floor(env_name: str, episodes: int = FLOOR_EPISODES, seed: int = 0) -> dict[str, float]:
    """The random policy's return in `env_name`: its mean, SD and FLOOR_QUANTILE over the first episode of each
    of `episodes` copies (each run to its first termination or truncation)."""
    import jax
    import jax.numpy as jnp

    from possjax import envs

    env, params = envs.make(env_name)
    spec = env.spec

    def action(key):
        if spec.discrete:
            return jax.random.randint(key, (), 0, spec.num_actions)
        low, high = (jnp.asarray(x, jnp.float32) for x in (spec.action_low, spec.action_high))
        return jax.random.uniform(key, low.shape, jnp.float32, low, high)

    def first_episode(key):
        k_reset, k_run = jax.random.split(key)
        _, state = env.reset(k_reset, params)

        def body(carry):  # one step; the copies stepped together until every one's first episode has ended
            state, total, done, t = carry
            k_act, k_step = jax.random.split(jax.random.fold_in(k_run, t))
            _, state, reward, terminated, truncated, _ = env.step(k_step, state, action(k_act), params)
            total = total + jnp.where(done, 0.0, reward)
            return state, total, done | terminated | truncated, t + 1

        carry = (state, jnp.zeros(()), jnp.zeros((), bool), jnp.zeros((), jnp.int32))
        _, total, done, _ = jax.lax.while_loop(lambda c: ~c[2] & (c[3] < spec.max_episode_steps), body, carry)
        return total, done

    run = jax.jit(jax.vmap(first_episode), compiler_options=env.xla_options)
    totals, done = (np.asarray(x) for x in run(jax.random.split(jax.random.PRNGKey(seed), episodes)))
    if not done.all():
        raise RuntimeError(f"{env_name}: {int((~done).sum())} episodes did not end within the time limit")
    return {"mean": float(np.mean(totals)), "sd": float(np.std(totals, ddof=1)),
            "q95": float(np.quantile(totals, FLOOR_QUANTILE))}


def measure_floors(names=("cartpole", "stochastic_cartpole", "lunar_lander", "sparse_lunar_lander", "hopper",
                          "sparse_hopper", "walker2d", "sparse_walker2d", "two_state")) -> dict[str, dict[str, float]]:
    return {name: measure_floor(name) for name in names}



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
    quorum: float = 1.0  # fraction of the parts that must hold (1: all of them; 0: at least one), rounded down
    margin: float = 0.1  # "≈" / "≥": δ as this fraction of the larger |group mean| (across envs: judge.ACROSS_MARGIN)
    margin_of_return: bool = False  # δ as `margin` × |A's return| in the window (for statistics near 0, e.g. rise)
    reading: str = ""
    code_note: str = ""
    # A difference of effects ("less pronounced than in …"): the effect of A over B in the claim's envs against
    # the same effect in these envs, on per-env normalised final returns (`versus_parts`).
    versus: tuple[str, ...] = ()
    # A part in an env whose runs hold fewer episodes per seed than this is not measurable ("even after 5000
    # episodes" says nothing of a curve at 1,500).
    min_episodes: int = 0

    @property
    def all_envs(self) -> tuple[str, ...]:
        """Every env the sentence is about (its envs, then those its effect is compared with)."""
        return tuple(dict.fromkeys(self.envs + self.versus))

    @property
    def pooled(self) -> bool:
        """One comparison over several envs (across envs, or a difference of effects): judged on part of its envs
        it decides nothing."""
        return self.across or bool(self.versus)


ENS, DQN, MEV, PDQN = r"^ens ", r"^DQN$", r"^MV-PDQN mev$", r"^MV-PDQN"
LOGVAR25, LOGVAR50 = r"^MV-PDQN logvar b=0\.25$", r"^MV-PDQN logvar b=0\.5$"
BAYES, EMA, NO_UPDATE, UPDATED = r"^ens \S+ bayes ", r"^ens \S+ ema ", r"^ens \S+ none ", r"^ens \S+ (bayes|ema) "
CONSERVATIVE, INDEPENDENT = r"^ens conservative ", r"^ens independent "
ZEROSTEP, ONESTEP, DDPG = r"^zerostep (gaussian|quantile)$", r"^onestep ", r"^DDPG$"
SINGLE = (DQN, MEV, LOGVAR25, LOGVAR50)
SINGLE_NETWORK = r"^(DQN|MV-PDQN)"
SIGMAS = tuple(rf"sigma={s}$" for s in (r"0\.1", r"0\.5", r"1\.0", r"3\.0"))

CLAIMS: tuple[Claim, ...] = (
    # --- §6.3 ---
    Claim("cartpole_converges_in_1000", ("fig7_1", "fig7_2"), "§6.3",
          "CartPole-v1 is only tested for 1000 steps as almost all agents were able to converge to an optimum "
          "policy in that time", ("cartpole",), ((r".", CARTPOLE_SOLVED),), ">", each_config=True, quorum=0.8,
          reading="1000 steps: read as 1,000 episodes, the budget of the thesis's CartPole-v1 curves (the sentence "
                  "before counts the budget in episodes, and 1,000 env steps are two episodes at CartPole-v1's "
                  "maximum of 500); converged: the final return above CartPole-v1's solved threshold of 475; almost "
                  "all: at least 80 % of the figure's configs rounded down, never all of them (3 of Figure 7.1's "
                  "4, 10 of Figure 7.2's 13); the returns are those of the ε-greedy training episodes (ε = 0.1, "
                  "§6.3): the runs keep no greedy evaluation, so an agent whose greedy policy is optimal can still "
                  "end below 475 through its random actions"),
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
          statistic="rise", min_episodes=5000,
          reading="trend upward: the return in the last 10 % of the budget above that in the 10 % before it; even "
                  "after 5000 episodes: not measurable on runs of fewer episodes per seed"),
    Claim("single_network_plateaus", ("fig7_2",), "§7.2", "while the single-network curves plateau",
          ("lunar_lander", "stochastic_cartpole"), ((DQN, 0.0),), "≈", statistic="rise", margin=0.05,
          margin_of_return=True, min_episodes=5000,
          reading="plateau: the return in the last 10 % of the budget within 5 % of its own level of that in the "
                  "10 % before it; after 5000 episodes (the sentence's): not measurable on runs of fewer episodes "
                  "per seed"),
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
          ("stochastic_cartpole", "sparse_lunar_lander"), ((BAYES, NO_UPDATE), (EMA, NO_UPDATE)), "<",
          versus=("cartpole", "lunar_lander"),
          reading="a difference of effects: the effect of an update method, its final return minus no update's per "
                  "seed on each env's min–max normalised scale, averaged over the other two tasks (e_other), "
                  "against the same effect averaged over CartPole and LunarLander, where the sentences before put "
                  "it (e_named); less pronounced: smaller in magnitude, |e_other| < e_named, which is two "
                  "comparisons, e_named − e_other > 0 and e_named + e_other > 0; Bayes and EMA each",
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
          "slightly better", ("lunar_lander",), ((CONSERVATIVE, INDEPENDENT),), ">",
          reading="the more challenging environments: LunarLander-v3, the one env of Figure 7.2's four that CartPole "
                  "and the next sentence's \"other two\" leave (those read as StochasticCartPole and "
                  "SparseLunarLander, target_same_stochastic); the sentence's plural cannot be kept with four envs",
          code_note=CODE_CONSERVATIVE),
    Claim("target_same_stochastic", ("fig7_2",), "§7.2", "In the other two environments, there is no substantial "
          "difference", ("stochastic_cartpole", "sparse_lunar_lander"), ((CONSERVATIVE, INDEPENDENT),), "≈",
          reading="the other two: StochasticCartPole and SparseLunarLander, the two of Figure 7.2's four envs that "
                  "the paragraph before also sets apart from CartPole and LunarLander (\"in the other tasks\"); "
                  "the sentence before's \"more challenging environments\" is then LunarLander-v3 "
                  "(conservative_better_harder); no substantial difference: within 10 % of the larger mean, in each "
                  "of the two", code_note=CODE_CONSERVATIVE),
    Claim("action_rule_little_difference", ("fig7_2",), "§7.2",
          "Both action selection methods seem to perform very similarly", DISCRETE, ((r" mev$", r" vote$"),), "≈",
          reading="in each env, within 10 %"),
    Claim("updates_some_effect", ("fig7_2",), "§7.2", "Possibility updates seem to have some effect on performance",
          DISCRETE, ((UPDATED, NO_UPDATE),), "≠", quorum=0.0,
          reading="some effect: the eight ensembles with a Bayes or EMA update, pooled, differ in final return from "
                  "the four without (≠, two-sided; contradicted where the two are shown within 10 % of each "
                  "other), in at least one of the four envs", code_note=CODE_EMA),
    Claim("dqn_worse_sparse_ll", ("fig7_2",), "§7.2", "DQN results are omitted for Sparse LunarLander, as its "
          "performance was substantially worse and obscures the comparison", ("sparse_lunar_lander",),
          ((DQN, ENS),), "<",
          reading="worse: DQN's final return below the twelve ensembles' as one group; \"substantially\" is given "
                  "no size (any difference both tests decide)", code_note=CODE_SPARSE_LL),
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
    Claim("sigma_can_be_suboptimal", ("figB5",), "§3.1", "In Appendix B, we demonstrate that different "
          "initializations of σ on a toy example can yield suboptimal policies", ("two_state",),
          tuple((a, b) for i, a in enumerate(SIGMAS) for b in SIGMAS[i + 1:]), "≠", quorum=0.0,
          reading="suboptimal: a width whose final return (Figure B.5's table) differs from another width's, so "
                  "that one of the two policies is not the best this MDP allows; can yield: at least one of the six "
                  "pairs of the four widths"),
    # --- §7.3, Figure 7.3, B.6 ---
    Claim("zerostep_below_ddpg", ("fig7_3",), "§7.3, Ch. 8",
          "In general, the possibilistic model based approaches underperform the DDPG baselines",
          CONTINUOUS, ((ZEROSTEP, DDPG),), "<", across=True,
          reading="in general: across the four envs, SparseHopper included (Ch. 8: \"both underperformed the DDPG "
                  "baseline\", no exception); §7.3's \"performs well for Sparse Hopper\" is a claim of its own "
                  "(zerostep_good_sparse_hopper), and the two may disagree", code_note=CODE_MODEL_BASED),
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
    Claim("mev_beats_logvar_and_dqn", ("conclusions",), "Ch. 8", "the tuning-free notion of maximum expected value "
          "outperformed other parameterized measures, such as log-variance weighting, as well as the classic DQN "
          "approach, particularly in environments lacking aleatoric uncertainty",
          ("cartpole", "lunar_lander", "sparse_lunar_lander"), ((MEV, LOGVAR25), (MEV, LOGVAR50), (MEV, DQN)), ">",
          across=True,
          reading="particularly in environments lacking aleatoric uncertainty: across the three deterministic envs, "
                  "where the sentence puts it (the next one has max-expected below DQN in the stochastic one); "
                  "above each β of log-variance weighting and above DQN", code_note=CODE_MV_LOSS),
    Claim("action_and_update_rules_no_shape", ("conclusions",), "Ch. 8", "The specific choices for action selection "
          "and update rules did not appear to significantly shape performance", DISCRETE,
          ((r"^ens .* mev$", r"^ens .* vote$"), (BAYES, EMA)), "≈", across=True,
          reading="across the four discrete envs, within a tenth of each env's range: the six ensembles with the "
                  "max-expected action against the six with voting, and the four with a Bayes update against the "
                  "four with EMA (the update rules; the ensembles without an update are the \"common ensemble "
                  "methods\" the sentence before compares them with)", code_note=CODE_EMA),
    Claim("ensembles_more_demanding", ("conclusions",), "Ch. 8", "ensembles are more computationally demanding than "
          "single-network approaches", DISCRETE, ((ENS, SINGLE_NETWORK),), ">", statistic="cost",
          reading="computationally demanding: a config's wall seconds per env step (table.csv's wall_seconds over "
                  "env_steps_per_seed × seeds: the command's own run of all its seeds, on its machine), on a log "
                  "scale; per env, each of the twelve ensembles against the geometric mean of the single-network "
                  "configs' (DQN and the three MV-PDQN), the ensembles as the samples; they share that baseline "
                  "and the machine's load, so the tests speak of these runs, not of machines in general; in each "
                  "env"),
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
    missing: tuple[str, ...] = ()  # the claim's envs that the runs judged here do not hold


@dataclasses.dataclass(frozen=True)
class Kept:
    """Per env and config what the claims built on final returns need (`finals_parts`): from a figure's runs
    (`kept_from_runs`) or from a folder's table.csv (experiments/report.py, where the finals are rounded)."""

    finals: dict[str, dict[str, np.ndarray]]  # env -> label -> per seed, the mean return of the final window
    reasons: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)  # env -> label -> not measurable
    episodes: dict[str, int] = dataclasses.field(default_factory=dict)  # env -> the fewest episodes a seed holds
    costs: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)  # env -> label -> wall s / env step
    slack: float = 0.0  # each per-seed final known within ± slack
    note: str = ""  # how the per-seed values were obtained, where not from the runs


def kept_from_runs(runs) -> Kept:
    finals, reasons, episodes, costs = {}, {}, {}, {}
    for r in runs:
        config = as_config(r)
        finals.setdefault(r.env, {})[r.label] = judge.window_means(config, judge.FINAL)
        reasons.setdefault(r.env, {})[r.label] = judge.not_measurable(config, judge.FINAL)
        held = min((len(x) for x in r.returns), default=0)
        episodes[r.env] = min(episodes.get(r.env, held), held)
        steps = float(sum(r.end_steps))
        costs.setdefault(r.env, {})[r.label] = r.wall_seconds / steps if steps > 0 else math.nan
    return Kept(finals, reasons, episodes, costs)


def floor_reasons(kept: Kept, floors: dict[str, dict[str, float]] | None = None) -> dict[str, str]:
    """The envs at their floor (see FLOORS): no config's final return, its mean over seeds, above the return that
    the random policy reaches in FLOOR_QUANTILE of its episodes; per env, the reason its comparisons of returns are
    not measurable."""
    floors = FLOORS if floors is None else floors
    out = {}
    for env, configs in kept.finals.items():
        if env not in floors or not configs:
            continue
        means = [float(np.nanmean(x)) for x in configs.values()]
        band = floors[env]["q95"]
        if max(means) <= band:
            out[env] = (f"{env}: every config at the env's floor (final returns {min(means):.3g} to {max(means):.3g}, "
                        f"mean over seeds; none above {band:.4g}, the return the random policy reaches in "
                        f"{FLOOR_QUANTILE:.0%} of its episodes)")
    return out


def normalised_slack(delta: np.ndarray, slack: float, span: float, span_slack: float) -> np.ndarray:
    """Per pair, the bound on |d* − d| for d = Δ / R, Δ known within ± slack and R within ± span_slack."""
    delta = np.asarray(delta, float)
    if not slack and not span_slack:
        return np.zeros(delta.shape)
    if not span > span_slack:
        return np.full(delta.shape, math.inf)
    corners = [(delta + e) / (span + r) for e in (-slack, slack) for r in (-span_slack, span_slack)]
    return np.max([np.abs(c - delta / span) for c in corners], axis=0)


def kept_group(kept: Kept, env: str, pattern: str, statistic: str) -> tuple[np.ndarray, float, str]:
    """Per seed the group's mean of the statistic (return or spread of the final window), its slack and why it
    is not measurable ("" if it is)."""
    labels = [label for label in kept.finals.get(env, {}) if re.search(pattern, label)]
    if not labels:
        raise ValueError(f"no config of the table matches {pattern!r}")
    rows = [kept.finals[env][label] for label in labels]
    if statistic == "spread":
        rows, slack = [judge.levene_deviation(x) for x in rows], 2 * kept.slack
    else:
        slack = kept.slack
    reasons = [x for label in labels if (x := kept.reasons.get(env, {}).get(label, ""))]
    return np.mean(rows, axis=0), slack, "; ".join(dict.fromkeys(reasons))


def kept_every(kept: Kept, env: str, statistic: str) -> np.ndarray:
    """The statistic's per-seed values of every config of `env`, the range an env's scores are normalised by."""
    rows = kept.finals[env].values()
    return np.concatenate([judge.levene_deviation(x) if statistic == "spread" else x for x in rows])


def _kept_compare(kept: Kept, name: str, a: np.ndarray, b, expect: str, margin: float, reading: str,
                  slack: float | np.ndarray, reason: str = "") -> judge.Verdict:
    """`judge.compare`, its tests redone with each difference known within ± `slack` (per pair or one for all)
    where the kept values are rounded."""
    v = judge.compare(name, a, b, expect, margin, reading, reason)
    if np.any(slack) and v.verdict == judge.PENDING:
        x, y = judge.paired(a, b)
        v = dataclasses.replace(v, **{**judge.paired_tests(x - y, expect, margin, slack=slack), "note": kept.note})
    return v


def finals_parts(claim: Claim, kept: Kept) -> list[Part]:
    """The claim's comparisons, pending, from final returns (or their spread, or the runs' cost) per env and
    config: per env, across envs, a difference of effects (`versus`) or the cost per env step."""
    window = WINDOWS[claim.window]
    if claim.window != "final" or claim.statistic not in ("return", "spread", "cost"):
        raise ValueError(f"{claim.id}: {claim.statistic} in the {claim.window} window is not a statistic of the "
                         "final returns")
    reading = f"{window.describe()}; {claim.reading}".strip("; ") if claim.statistic != "cost" else claim.reading
    have = lambda env, pattern: env in kept.finals and any(re.search(pattern, x) for x in kept.finals[env])
    parts = []
    for a_pattern, b_pattern in split_pairs(claim, (x for env in claim.all_envs for x in kept.finals.get(env, {}))):
        name = f"{claim.id}: {a_pattern} vs {b_pattern}"
        constant = not isinstance(b_pattern, str)
        envs = [e for e in claim.all_envs if have(e, a_pattern) and (constant or have(e, b_pattern))]
        if claim.statistic == "cost":
            for env in envs:
                costs = kept.costs.get(env, {})
                a = np.log([costs.get(x, math.nan) for x in kept.finals[env] if re.search(a_pattern, x)])
                base = float(np.mean(np.log([costs.get(x, math.nan) for x in kept.finals[env]
                                             if re.search(b_pattern, x)])))
                v = judge.compare(name, a, base, claim.expect, math.nan, reading,
                                  "" if np.all(np.isfinite(a)) and math.isfinite(base) else "no wall time kept")
                parts.append(Part(claim.id, env, f"log cost {a_pattern}", f"log cost {b_pattern} (geometric mean)", v))
            continue
        if claim.versus:
            named = [e for e in claim.versus if e in envs]
            other = [e for e in claim.envs if e in envs]
            if not named or not other:
                continue
            effects, slacks, reasons = {}, {}, []
            for env in named + other:
                a, slack_a, reason_a = kept_group(kept, env, a_pattern, claim.statistic)
                b, slack_b, reason_b = kept_group(kept, env, b_pattern, claim.statistic)
                every = kept_every(kept, env, claim.statistic)
                span = float(np.max(every) - np.min(every))
                effects[env] = (a - b) / span if span > 0 else np.zeros_like(a)
                slacks[env] = normalised_slack(a - b, slack_a + slack_b, span, 2 * slack_a)
                reasons += [f"{env}: {r}" for r in (reason_a, reason_b) if r]
            n = min(len(x) for x in effects.values())
            mean = lambda envs_, d: np.mean([d[e][:n] for e in envs_], axis=0)
            e_named, e_other = mean(named, effects), mean(other, effects)
            slack = mean(named, slacks) + mean(other, slacks)
            text = (f"{reading}; effect: {a_pattern} minus {b_pattern} per seed, on each env's min–max normalised "
                    f"scale; e_named over {', '.join(named)}, e_other over {', '.join(other)}")
            for sign, b_text in ((1.0, "e_other"), (-1.0, "−e_other")):
                v = _kept_compare(kept, f"{name}: e_named > {b_text}", e_named, sign * e_other, ">", math.nan, text,
                                  slack, "; ".join(reasons))
                parts.append(Part(claim.id, f"effect in {', '.join(other)} vs in {', '.join(named)}",
                                  f"e_named: {a_pattern} − {b_pattern}", b_text, v, tuple(named + other)))
            continue
        if claim.across:
            if len(envs) < len([e for e in claim.envs if e in kept.finals]):
                continue
            norm_a, norm_b, slacks, reasons = [], [], [], []
            for env in envs:
                a, slack_a, reason_a = kept_group(kept, env, a_pattern, claim.statistic)
                b, slack_b, reason_b = kept_group(kept, env, b_pattern, claim.statistic)
                every = kept_every(kept, env, claim.statistic)
                low, high = float(np.min(every)), float(np.max(every))
                a, b = judge.paired(a, b)
                norm_a.append(judge.normalise(a, (low, high)))
                norm_b.append(judge.normalise(b, (low, high)))
                slacks.append(normalised_slack(a - b, slack_a + slack_b, high - low, 2 * slack_a))
                reasons += [f"{env}: {r}" for r in (reason_a, reason_b) if r]
            slack = np.concatenate(slacks)
            v = judge.across_normalised(name, norm_a, norm_b, claim.expect, envs, reading, "; ".join(reasons),
                                        slack=slack if np.any(slack) else None)
            if np.any(slack):
                v = dataclasses.replace(v, note=f"{kept.note}; the label-swap p from those rounded values"
                                        if claim.expect != "≈" else kept.note)
            parts.append(Part(claim.id, "across envs", a_pattern, str(b_pattern), v, tuple(envs)))
            continue
        for env in envs:
            a, slack_a, reason_a = kept_group(kept, env, a_pattern, claim.statistic)
            b, slack_b, reason_b = ((float(b_pattern), 0.0, "") if constant
                                    else kept_group(kept, env, b_pattern, claim.statistic))
            margin = (judge.relative_margin(a, b, claim.margin) if claim.expect in ("≈", "≠", "≥") else math.nan)
            v = _kept_compare(kept, name, a, b, claim.expect, margin, reading, slack_a + slack_b,
                              "; ".join(r for r in (reason_a, reason_b) if r))
            parts.append(Part(claim.id, env, a_pattern, str(b_pattern), v))
    return parts


def part_envs(part: Part, claim: Claim | None = None, kept: Kept | None = None) -> tuple[str, ...]:
    """The envs a part compares: its own; an across-env part judged before parts named theirs, the claim's envs
    that the runs hold."""
    if part.envs:
        return part.envs
    if part.env == "across envs" and claim is not None:
        return tuple(e for e in claim.all_envs if kept is None or e in kept.finals)
    return (part.env,)


def apply_rules(claim: Claim, parts: list[Part], kept: Kept) -> list[Part]:
    """Parts that the kept runs cannot measure, whatever their numbers: in an env whose runs hold fewer episodes
    per seed than the sentence speaks of (`Claim.min_episodes`), and, for statistics of returns, in an env at its
    floor (`floor_reasons`; across envs or between effects, any such env)."""
    floors = floor_reasons(kept) if claim.statistic in FLOOR_STATISTICS else {}
    out = []
    for p in parts:
        envs = part_envs(p, claim, kept)
        why = [f"{env}: {kept.episodes[env]:,} episodes per seed, the sentence speaks of {claim.min_episodes:,}"
               for env in envs if claim.min_episodes and kept.episodes.get(env, math.inf) < claim.min_episodes]
        why += [floors[env] for env in envs if env in floors]
        if why and p.verdict.verdict != judge.NOT_MEASURABLE:
            reason = "; ".join(x for x in (p.verdict.reason, *why) if x)
            p = dataclasses.replace(p, verdict=dataclasses.replace(
                p.verdict, verdict=judge.NOT_MEASURABLE, reason=reason, verdict_t="", verdict_flip="",
                p_adj=math.nan, p_flip_adj=math.nan))
        out.append(p)
    return out


def matching(runs, pattern: str) -> list:
    return [r for r in runs if re.search(pattern, r.label)]


def split_pairs(claim: Claim, labels) -> list[tuple[str, str | float]]:
    """The claim's pairs, A split into its configs among `labels` (exact label patterns) when `each_config`."""
    if not claim.each_config:
        return list(claim.pairs)
    labels = list(dict.fromkeys(labels))
    return [(f"^{re.escape(label)}$", b) for a, b in claim.pairs for label in labels if re.search(a, label)]


def margin_for(claim: Claim, a_runs, a: np.ndarray, b: np.ndarray | float, window: judge.Window) -> float:
    if claim.expect not in ("≈", "≠", "≥"):
        return math.nan
    if claim.margin_of_return:
        level = np.mean([judge.window_means(as_config(r), window) for r in a_runs])
        return claim.margin * max(abs(float(level)), 1.0)
    return judge.relative_margin(a, b, claim.margin)


def pending_parts(claim: Claim, runs, kept: Kept | None = None) -> list[Part]:
    """The claim's comparisons on `runs`, not yet judged (`judge.judge` decides them, as one report), with the
    rules of `apply_rules` applied (`kept`: `kept_from_runs(runs)`, computed once per report)."""
    kept = kept_from_runs(runs) if kept is None else kept
    if claim.versus or claim.statistic == "cost":
        return apply_rules(claim, finals_parts(claim, kept), kept)
    return apply_rules(claim, _run_parts(claim, runs), kept)


def _run_parts(claim: Claim, runs) -> list[Part]:
    window = WINDOWS[claim.window]
    parts = []
    envs = [e for e in claim.envs if any(r.env == e for r in runs)]
    for a_pattern, b_pattern in split_pairs(claim, (r.label for r in runs)):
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
    kept = kept_from_runs(runs)
    return judge_parts(claims, {c.id: pending_parts(c, runs, kept) for c in claims}, {r.env for r in runs})


def _not_run(claim: Claim, env: str) -> judge.Verdict:
    return judge.Verdict(f"{claim.id}: {env}", claim.expect, "", verdict=NOT_RUN, verdict_t=NOT_RUN,
                         verdict_flip=NOT_RUN)


def _undecided(verdict: str) -> str:
    return judge.INCONCLUSIVE if verdict in judge.DECIDED else verdict


def judge_parts(claims: list[Claim], pending: dict[str, list[Part]], envs_run=None) -> list[Result]:
    """The claims' pending parts (claim id -> its parts, in order) judged as one report, and each claim's verdict
    under each test and both together.

    `envs_run`: the envs the report's runs hold (None: every env the claims name). A claim about envs the runs do
    not hold is judged on the others as if each missing env's comparisons were there and undecided: a claim
    about each env is then never supported (one missing env could fail it), a counterexample still contradicts
    it, and "at least one" still holds where one env shows it; a comparison across envs or between effects
    decides nothing on part of its envs (inconclusive)."""
    flat = [p for c in claims for p in pending[c.id]]
    judged = iter(judge.judge([p.verdict for p in flat]))
    results = []
    for c in claims:
        parts = tuple(dataclasses.replace(p, verdict=next(judged)) for p in pending[c.id])
        missing = tuple(e for e in c.all_envs if envs_run is not None and e not in envs_run)
        if not parts:
            results.append(Result(c, NOT_RUN, (), NOT_RUN, NOT_RUN, missing))
        elif c.expect == "?":
            results.append(Result(c, judge.REPORTED, parts, judge.REPORTED, judge.REPORTED, missing))
        else:
            verdicts = [p.verdict for p in parts]
            if missing and not c.pooled:
                per_env = len({(p.a, p.b) for p in parts})
                verdicts += [_not_run(c, env) for env in missing for _ in range(per_env)]
            verdict_t, verdict_flip, verdict = judge.claim_verdicts(verdicts, c.quorum)
            if missing and c.pooled:
                verdict_t, verdict_flip = _undecided(verdict_t), _undecided(verdict_flip)
                verdict = judge.agreed(verdict_t, verdict_flip)
            results.append(Result(c, verdict, parts, verdict_t, verdict_flip, missing))
    return results


# --- reports ------------------------------------------------------------------------------------------------


VERDICTS = (judge.SUPPORTED, judge.CONTRADICTED, judge.FRAGILE, judge.INCONCLUSIVE, judge.NOT_MEASURABLE,
            judge.REPORTED, NOT_RUN)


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
                 if r.verdict_t and r.verdict_t != NOT_RUN and r.verdict != judge.REPORTED else "")
        lines += [f"### {c.id}", "", f"“{c.quote}” ({c.section}). **{r.verdict}**{tests}.", ""]
        if c.reading:
            lines += [f"Reading: {c.reading}.", ""]
        if r.missing:
            lines += [f"Not run here: {', '.join(r.missing)}. "
                      + ("Judged on part of its envs, this comparison decides nothing (at most inconclusive)."
                         if c.pooled else "Each missing env counts as an undecided part: the claim cannot be "
                         "supported on the envs run alone where it is about each of them."), ""]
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
