"""experiments/claims.py: the readings that decide verdicts, each pinned on synthetic runs whose right verdict is
known (numpy only, no training): a comparative sentence as a difference of effects, a claim about envs that did
not run, "almost all" of a few agents, "after 5000 episodes" on shorter runs, the env's floor, the runs' cost."""

import dataclasses

import numpy as np
import pytest

from possjax.experiments import claims, judge
from test_claims import JITTER10, SHARED10, by_id, claim, run

BY_ID = {c.id: c for c in claims.CLAIMS}
UPDATES = ("ens c bayes mev", "ens c ema mev", "ens c none mev")


def update_runs(effects: dict[str, float], level: float = 200.0):
    """Per env, Bayes and EMA `effects[env]` above no update (10 seeds, well above every env's floor)."""
    out = []
    for env, effect in effects.items():
        out += [run(env, "ens c bayes mev", level + SHARED10 + effect + JITTER10),
                run(env, "ens c ema mev", level + SHARED10 + effect - 0.5 * JITTER10[::-1]),
                run(env, "ens c none mev", level + SHARED10)]
    return out


# --- "less pronounced effects in the other tasks": a difference of effects -----------------------------------


def test_less_pronounced_is_the_effect_elsewhere_against_the_effect_in_cartpole_and_lunar_lander():
    c = BY_ID["update_effect_small_elsewhere"]
    assert c.versus == ("cartpole", "lunar_lander") and c.envs == ("stochastic_cartpole", "sparse_lunar_lander")
    big_here = update_runs({"cartpole": 60, "lunar_lander": 60, "stochastic_cartpole": 2, "sparse_lunar_lander": -2})
    (r,) = claims.evaluate_all([c], big_here)
    assert len(r.parts) == 4 and all(p.verdict.verdict == judge.SUPPORTED for p in r.parts)
    assert r.verdict == judge.SUPPORTED and not r.missing


def test_less_pronounced_is_not_shown_by_small_effects_everywhere():
    """Both effects within 10 % of no update everywhere: the old reading (equivalence elsewhere) held, but the
    effect elsewhere is not smaller than in CartPole and LunarLander."""
    small_everywhere = update_runs({e: 1.0 for e in ("cartpole", "lunar_lander", "stochastic_cartpole",
                                                      "sparse_lunar_lander")})
    (r,) = claims.evaluate_all([BY_ID["update_effect_small_elsewhere"]], small_everywhere)
    assert r.verdict != judge.SUPPORTED
    assert any(p.verdict.verdict != judge.SUPPORTED for p in r.parts)


def test_a_larger_effect_elsewhere_of_the_other_sign_is_not_less_pronounced():
    runs = update_runs({"cartpole": 30, "lunar_lander": 30, "stochastic_cartpole": -90, "sparse_lunar_lander": -90})
    (r,) = claims.evaluate_all([BY_ID["update_effect_small_elsewhere"]], runs)
    # e_named − e_other > 0 holds, e_named + e_other > 0 fails the other way
    assert [p.verdict.verdict for p in r.parts][1::2] == [judge.CONTRADICTED] * 2
    assert r.verdict == judge.CONTRADICTED


def test_a_difference_of_effects_on_part_of_its_envs_decides_nothing():
    runs = update_runs({"cartpole": 60, "stochastic_cartpole": 2})
    (r,) = claims.evaluate_all([BY_ID["update_effect_small_elsewhere"]], runs)
    assert r.missing == ("sparse_lunar_lander", "lunar_lander")
    assert all(p.verdict.verdict == judge.SUPPORTED for p in r.parts) and r.verdict == judge.INCONCLUSIVE


# --- a claim about envs the runs do not hold -----------------------------------------------------------------


def test_the_other_two_environments_are_both_judged():
    c = BY_ID["target_same_stochastic"]
    assert c.envs == ("stochastic_cartpole", "sparse_lunar_lander")
    assert BY_ID["conservative_better_harder"].envs == ("lunar_lander",)  # the four envs, one reading each
    same = [run(e, label, 200 + SHARED10 + (JITTER10 if "independent" in label else 0))
            for e in c.envs for label in ("ens conservative ema mev", "ens independent ema mev")]
    (r,) = claims.evaluate_all([c], same)
    assert r.verdict == judge.SUPPORTED and [p.env for p in r.parts] == list(c.envs)


def test_a_claim_about_each_env_is_not_supported_where_one_did_not_run():
    c = BY_ID["target_same_stochastic"]
    same = [run("stochastic_cartpole", label, 200 + SHARED10 + (JITTER10 if "independent" in label else 0))
            for label in ("ens conservative ema mev", "ens independent ema mev")]
    (r,) = claims.evaluate_all([c], same)
    assert r.parts[0].verdict.verdict == judge.SUPPORTED
    assert r.missing == ("sparse_lunar_lander",) and r.verdict == judge.INCONCLUSIVE
    assert "Not run here: sparse_lunar_lander" in claims.markdown([r])


def test_a_counterexample_contradicts_a_claim_about_each_env_even_where_another_did_not_run():
    runs = [run("e1", "A", SHARED10 - 40 + JITTER10), run("e1", "B", SHARED10)]
    (r,) = claims.evaluate_all([claim(envs=("e1", "e2"))], runs)
    assert r.missing == ("e2",) and r.verdict == judge.CONTRADICTED


def test_at_least_one_env_holds_where_another_did_not_run():
    runs = [run("e1", "A", SHARED10 + 40 + JITTER10), run("e1", "B", SHARED10)]
    (r,) = claims.evaluate_all([claim(envs=("e1", "e2"), expect="≠", quorum=0.0)], runs)
    assert r.missing == ("e2",) and r.verdict == judge.SUPPORTED


def test_in_general_across_part_of_the_envs_decides_nothing():
    c = BY_ID["zerostep_below_ddpg"]
    assert c.envs == claims.CONTINUOUS, "Ch. 8: both underperformed, SparseHopper included"
    runs = [run("hopper", "zerostep gaussian", SHARED10 + JITTER10), run("hopper", "zerostep quantile", SHARED10),
            run("hopper", "DDPG", SHARED10 + 300)]
    (r,) = claims.evaluate_all([c], runs)
    assert r.parts[0].verdict.verdict == judge.SUPPORTED and r.verdict == judge.INCONCLUSIVE
    assert r.missing == ("sparse_hopper", "walker2d", "sparse_walker2d")


# --- "almost all" of a few agents, and what the returns are -------------------------------------------------


@pytest.mark.parametrize("supported, n, expected", [
    (3, 4, judge.SUPPORTED),  # almost all of 4: 3, not all 4
    (10, 13, judge.SUPPORTED),  # ⌊0.8 · 13⌋ = 10
    (9, 13, judge.INCONCLUSIVE),
    (1, 2, judge.SUPPORTED),
])
def test_almost_all_is_rounded_down_never_all_of_a_few(supported, n, expected):
    verdicts = [judge.SUPPORTED] * supported + [judge.INCONCLUSIVE] * (n - supported)
    assert judge.quorum_verdict(verdicts, 0.8) == expected


def test_the_cartpole_budget_sentence_quotes_steps_and_says_how_it_is_read():
    c = BY_ID["cartpole_converges_in_1000"]
    assert "1000 steps" in c.quote and "[episodes]" not in c.quote
    assert "read as 1,000 episodes" in c.reading and "ε-greedy training episodes" in c.reading
    runs = [run("cartpole", f"agent {k}", 490 + k + 4 * JITTER10) for k in range(3)]
    runs += [run("cartpole", "slow agent", 300 + 40 * JITTER10)]
    (r,) = claims.evaluate_all([c], runs)
    assert [p.verdict.verdict for p in r.parts].count(judge.SUPPORTED) == 3 and r.verdict == judge.SUPPORTED


# --- "even after 5000 episodes" ------------------------------------------------------------------------------


@pytest.mark.parametrize("cid", ["ensemble_curves_still_rise", "single_network_plateaus"])
def test_after_5000_episodes_is_not_measurable_on_shorter_runs(cid):
    c = BY_ID[cid]
    assert c.min_episodes == 5000
    label = "ens c ema mev" if cid == "ensemble_curves_still_rise" else "DQN"
    short = [run("lunar_lander", label, 100 + SHARED10, episodes=1500)]
    (r,) = claims.evaluate_all([c], short)
    assert r.parts[0].verdict.verdict == judge.NOT_MEASURABLE and "1,500 episodes" in r.parts[0].verdict.reason
    full = [run("lunar_lander", label, 100 + SHARED10, episodes=5000)]
    (r,) = claims.evaluate_all([c], full)
    assert r.parts[0].verdict.verdict != judge.NOT_MEASURABLE


# --- the env's floor -----------------------------------------------------------------------------------------


def test_every_config_at_the_floor_makes_the_envs_comparisons_not_measurable():
    floor = claims.FLOORS["sparse_lunar_lander"]["q95"]
    at_floor = [run("sparse_lunar_lander", "A", floor - 1 + 0.3 * JITTER10 + 0.4),
                run("sparse_lunar_lander", "B", floor - 1 + 0.01 * JITTER10)]
    (r,) = claims.evaluate_all([claim(envs=("sparse_lunar_lander",))], at_floor)
    assert r.verdict == judge.NOT_MEASURABLE and "floor" in r.parts[0].verdict.reason
    one_learns = [dataclasses.replace(at_floor[0], returns=[x + 5 for x in at_floor[0].returns]), at_floor[1]]
    (r,) = claims.evaluate_all([claim(envs=("sparse_lunar_lander",))], one_learns)
    assert r.verdict == judge.SUPPORTED


def test_the_floor_is_the_random_policys_95th_percentile():
    kept = claims.Kept({"sparse_lunar_lander": {"A": np.array([-5.8, -5.3]), "B": np.array([-5.6, -5.5])},
                        "cartpole": {"A": np.array([300.0, 400.0])}, "unknown_env": {"A": np.array([0.0])}})
    reasons = claims.floor_reasons(kept)
    assert set(reasons) == {"sparse_lunar_lander"}, "no config above the band; an env with no measured floor has none"
    assert claims.FLOORS["sparse_lunar_lander"]["q95"] < -4 < claims.FLOORS["cartpole"]["q95"]
    assert claims.floor_reasons(kept, {"cartpole": {"q95": 340.0}}) == {}  # 350 on average: above it
    assert set(claims.floor_reasons(kept, {"cartpole": {"q95": 350.0}})) == {"cartpole"}  # at it: not above


def test_an_across_env_comparison_with_an_env_at_its_floor_is_not_measurable():
    floor = claims.FLOORS["sparse_lunar_lander"]["q95"]
    runs = [run("cartpole", "A", 300 + SHARED10 / 3 + 20 + JITTER10), run("cartpole", "B", 300 + SHARED10 / 3),
            run("sparse_lunar_lander", "A", floor - 2 + JITTER10 / 10), run("sparse_lunar_lander", "B", floor - 2 + 0 * JITTER10)]
    (r,) = claims.evaluate_all([claim(envs=("cartpole", "sparse_lunar_lander"), across=True)], runs)
    assert r.verdict == judge.NOT_MEASURABLE and "sparse_lunar_lander" in r.parts[0].verdict.reason


# --- the claims declared from Chapter 8, §7.2 and §3.1 -------------------------------------------------------


def test_ensembles_cost_more_per_env_step_from_the_runs_wall_time():
    c = BY_ID["ensembles_more_demanding"]
    runs = []
    for env in ("cartpole", "stochastic_cartpole", "lunar_lander", "sparse_lunar_lander"):
        runs += [dataclasses.replace(run(env, f"ens {t} {u} {a}", 300 + SHARED10), wall_seconds=500.0 + 7 * k + j + i)
                 for i, t in enumerate(("conservative", "independent")) for k, u in enumerate(("bayes", "ema", "none"))
                 for j, a in enumerate(("mev", "vote"))]
        runs += [dataclasses.replace(run(env, label, 300 + SHARED10), wall_seconds=60.0 + 5 * j)
                 for j, label in enumerate(("DQN", "MV-PDQN mev", "MV-PDQN logvar b=0.25", "MV-PDQN logvar b=0.5"))]
    (r,) = by_id(claims.evaluate_all([c], runs)).values()
    assert len(r.parts) == 4 and all(p.verdict.n == 12 for p in r.parts)
    assert r.verdict == judge.SUPPORTED
    cheap = [dataclasses.replace(x, wall_seconds=60.0 + (x.wall_seconds % 7)) if x.label.startswith("ens") else x
             for x in runs]
    (r,) = claims.evaluate_all([c], cheap)
    assert r.verdict != judge.SUPPORTED


def test_some_effect_needs_one_env_and_is_contradicted_only_by_all():
    c = BY_ID["updates_some_effect"]
    assert c.quorum == 0.0 and c.expect == "≠"
    one = update_runs({"cartpole": 60, "stochastic_cartpole": 0.0, "lunar_lander": 0.0, "sparse_lunar_lander": 0.0})
    (r,) = claims.evaluate_all([c], one)
    assert [p.verdict.verdict for p in r.parts][0] == judge.SUPPORTED and r.verdict == judge.SUPPORTED


def test_the_new_declarations_name_the_thesis_sentences_envs():
    assert BY_ID["dqn_worse_sparse_ll"].envs == ("sparse_lunar_lander",)
    assert BY_ID["dqn_worse_sparse_ll"].pairs == ((claims.DQN, claims.ENS),)
    assert BY_ID["mev_beats_logvar_and_dqn"].envs == ("cartpole", "lunar_lander", "sparse_lunar_lander")
    assert len(BY_ID["sigma_can_be_suboptimal"].pairs) == 6 and BY_ID["sigma_can_be_suboptimal"].quorum == 0.0
    assert BY_ID["sigma_can_be_suboptimal"].figures == ("figB5",)


def test_an_across_env_part_that_names_no_envs_is_checked_on_the_claims_envs():
    """A part kept from a claims.json written before parts named their envs still meets the floor rule."""
    floor = claims.FLOORS["sparse_lunar_lander"]["q95"]
    kept = claims.Kept({"cartpole": {"A": np.array([300.0, 400.0]), "B": np.array([310.0, 390.0])},
                        "sparse_lunar_lander": {"A": np.array([floor - 1] * 2), "B": np.array([floor - 1.5] * 2)}})
    c = claim(envs=("cartpole", "sparse_lunar_lander"), across=True)
    old = claims.Part(c.id, "across envs", "^A", "^B", judge.Verdict("x", ">", ""))
    (part,) = claims.apply_rules(c, [old], kept)
    assert part.verdict.verdict == judge.NOT_MEASURABLE and "sparse_lunar_lander" in part.verdict.reason
