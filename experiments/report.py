"""The reproduction's summary: `python -m experiments.report [out=reproduce] [to=reports]`.

Copies every figure folder that `experiments.reproduce` wrote under `out` (figure, table, claims; the 3-seed
folders and the `_<N>seeds` ones) to `to`, judges every figure folder `to` then holds again from the per-seed
values it keeps, with the claims as experiments/claims.py declares them now (`rejudge`: no training), and writes `to/summary.md` from them, those of earlier reproductions too:
one row per thesis claim and figure, with its verdict from the largest seed set that ran the claim (a smaller set
may cover more of its envs), which of the two tests decided it, the budget it was judged at (a fraction of the
thesis's is marked), and the verdict on seeds 0–2 alone beside it (the same runs' first seeds, not an independent
replication); then the measured correlation of per-seed finals across configs, which says how much the pairing of
seeds narrows a difference. The beyond-the-thesis figures are copied, judged again and left out of the summary:
their claims are possjax's hypotheses, not the thesis's.

Re-judging a folder whose claims.json keeps each comparison's per-seed values (as `experiments.reproduce` writes
it) recomputes nothing but Holm's correction and the verdicts. A folder written before claims.json kept them holds
per seed only its table's final returns, rounded to 0.1: where a comparison is of final returns or of their spread
across seeds, its per-seed values are read back from the table, each within ± the rounding, and its sign-flip p
gets the bounds that rounding allows (`judge.paired_tests`); its t test is recomputed exactly from the n, mean and
interval that claims.json holds. For any other statistic the folder keeps no per-seed value: the sign-flip p is
known only to lie between its floor and 1, and a verdict that needs it stays unsettled under that test.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
import shutil
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from possjax.experiments import claims as claims_module
from possjax.experiments import judge, thesis

COPIED = ("table.md", "table.csv", "claims.md", "claims.json", "scales.json")
TABLE_ROUNDING = 0.05  # table.csv's per-seed finals are printed to 0.1: each within ± 0.05 of the run's value
REREAD = "per-seed values re-read from table.csv (rounded to 0.1)"
NOT_KEPT = "the folder keeps no per-seed values of this statistic: the sign-flip p is known only within its bounds"


def figure_folders(out: Path) -> dict[str, dict[int, Path]]:
    """Per figure, its folders by seed count (folders of the paper protocol only)."""
    from possjax.experiments.reproduce import FIGURES

    found: dict[str, dict[int, Path]] = {}
    for folder in sorted(out.iterdir()):
        match = re.fullmatch(r"(.+?)(?:_(\d+)seeds)?", folder.name)
        if match and match[1] in FIGURES and (folder / "claims.json").is_file():
            found.setdefault(match[1], {})[int(match[2] or thesis.SEEDS)] = folder
    return found


def budget_text(folder: Path) -> str:
    scales = json.loads((folder / "scales.json").read_text())
    parts = [f"{env} {max(1, round(thesis.episodes(env) * s)):,}" + ("" if s == 1 else f" ({s:.0%} of the thesis's)")
             for env, s in scales.items()]
    return ", ".join(parts)


def judged_in(result: dict) -> str:
    """The claim's envs that its verdict covers, and those not run (yet)."""
    c = result["claim"]
    declared = list(dict.fromkeys(c["envs"] + c.get("versus", [])))
    across, versus = c["across"], bool(c.get("versus"))
    # across envs (or between effects), a part names the envs that had runs (a claims.json written before parts
    # did: all declared ones)
    covered = (p.get("envs") or (declared if across else [p["env"]]) for p in result["parts"])
    judged = list(dict.fromkeys(e for envs in covered for e in envs))
    missing = [e for e in declared if e not in judged]
    if not judged:
        return f"not run: {', '.join(missing)}" if missing else ""
    where = ("across " if across else "effect in " if versus else "") + ", ".join(judged)
    return where + (f" (not run: {', '.join(missing)})" if missing else "")


# --- per-seed values a folder keeps --------------------------------------------------------------------------


def table_finals(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    """Per env, per config label: the per-seed final returns of the folder's table.csv (rounded to 0.1)."""
    found: dict[str, dict[str, np.ndarray]] = {}
    path = folder / "table.csv"
    if path.is_file():
        with path.open() as f:
            for row in csv.DictReader(f):
                found.setdefault(row["env"], {})[row["config"]] = np.array(row["per_seed"].split(), float)
    return found


def pairing(finals: dict[str, dict[str, np.ndarray]]) -> dict[str, float]:
    """Per env of `finals` (`table_finals`): the mean over pairs of configs of the correlation across seeds of
    their per-seed final returns."""
    return {env: judge.seed_correlation(list(configs.values())) for env, configs in finals.items()}


def _claim(data: dict) -> claims_module.Claim:
    fields = {f.name for f in dataclasses.fields(claims_module.Claim)}
    c = {k: v for k, v in data.items() if k in fields}
    return claims_module.Claim(**{**c, "figures": tuple(c["figures"]), "envs": tuple(c["envs"]),
                                  "versus": tuple(c.get("versus", ())),
                                  "pairs": tuple(tuple(pair) for pair in c["pairs"])})


def _verdict(data: dict) -> judge.Verdict:
    fields = {f.name: f for f in dataclasses.fields(judge.Verdict)}
    return judge.Verdict(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in fields})


def _constant_b(claim: claims_module.Claim, b: str) -> float | None:
    for _, pattern in claim.pairs:
        if not isinstance(pattern, str) and str(pattern) == b:
            return float(pattern)
    return None


def _check(what: str, kept: float, again: float, slack: float) -> None:
    if math.isfinite(kept) and not abs(kept - again) <= slack + 1e-9 * max(1.0, abs(kept)):
        raise ValueError(f"{what}: claims.json holds {kept!r}, table.csv gives {again!r} (± {slack:g})")


def _summary_sd(v: dict) -> float:
    """The sample SD of the differences from their mean's 95 % t interval."""
    n, half = v["n"], (v["high"] - v["low"]) / 2
    return half * math.sqrt(n) / float(stats.t.ppf(0.975, n - 1)) if n > 1 else math.nan


def _kept_label_swaps(n: int) -> tuple[float, str]:
    """The floor and method of the label-swap p that a folder written before kept: every 2^n swap up to 16 pairs,
    else 20,000 random ones (seed 0)."""
    if n <= 16:
        return 2.0 ** (1 - n), f"exact: all 2^{n} label swaps of the IQM difference (computed from the runs)"
    return 1 / 20_001, "Monte Carlo: 20,000 random label swaps of the IQM difference (seed 0; computed from the runs)"


def _per_env_again(claim: claims_module.Claim, part: dict, kept: claims_module.Kept) -> judge.Verdict:
    """A per-env comparison of a folder written before claims.json kept per-seed values, pending."""
    v = part["verdict"]
    n, diff, sd = v["n"], v["diff"], _summary_sd(v)
    constant = v["high"] - v["low"] <= 1e-12 * max(1.0, abs(diff))
    common = dict(name=v["name"], expect=v["expect"], reading=v["reading"], n=n, mean_a=v["mean_a"],
                  mean_b=v["mean_b"], diff=diff, low=v["low"], high=v["high"], margin=v["margin"], mean_d=diff,
                  sd=0.0 if constant else sd)
    summary = (n, diff, 0.0 if constant else sd)
    if constant:  # every difference is the mean: the per-seed differences are known exactly
        d = np.full(n, diff)
        return judge.Verdict(**common, **judge.paired_tests(d, v["expect"], v["margin"], t_summary=summary))
    if claim.window == "final" and claim.statistic in ("return", "spread") and part["env"] in kept.finals:
        a, slack_a, _ = claims_module.kept_group(kept, part["env"], part["a"], claim.statistic)
        constant_b = _constant_b(claim, part["b"])
        b, slack_b = ((constant_b, 0.0) if constant_b is not None
                      else claims_module.kept_group(kept, part["env"], part["b"], claim.statistic)[:2])
        a, b = judge.paired(a, b)
        if len(a) != n:
            raise ValueError(f"{v['name']}: {n} paired seeds in claims.json, {len(a)} in table.csv")
        _check(f"{v['name']}: mean of A", v["mean_a"], float(np.mean(a)), slack_a)
        _check(f"{v['name']}: mean of B", v["mean_b"], float(np.mean(b)), slack_b)
        _check(f"{v['name']}: SD of A − B", sd, float(np.std(a - b, ddof=1)),
               (slack_a + slack_b) * math.sqrt(n / (n - 1)))
        tests = judge.paired_tests(a - b, v["expect"], v["margin"], slack=slack_a + slack_b, t_summary=summary)
        return judge.Verdict(**common, **{**tests, "note": REREAD}, scores_a=tuple(map(float, a)),
                             scores_b=tuple(map(float, b)))
    # the t test from the kept summary; the sign-flip p somewhere between its floor and 1
    t = judge.paired_tests(np.zeros(n), v["expect"], v["margin"], t_summary=summary)
    floor = judge.flip_floor(n, v["expect"])
    return judge.Verdict(**common, p=t["p"], decides=t["decides"], p_flip=math.nan, decides_flip=t["decides"],
                         p_flip_bounds=(floor, 1.0), flip_method="not computed", flip_floor=floor, note=NOT_KEPT)


def _across_again(claim: claims_module.Claim, part: dict, kept: claims_module.Kept) -> judge.Verdict:
    """An across-env comparison of a folder written before claims.json kept per-seed values, pending."""
    v = part["verdict"]
    envs = part.get("envs") or list(claim.envs)
    n, expect = v["n"], v["expect"]
    kept_floor, kept_method = _kept_label_swaps(n)
    if (claim.window != "final" or claim.statistic not in ("return", "spread")
            or any(e not in kept.finals for e in envs)):
        # nothing per seed: the label-swap p is the one kept; the t test's p anywhere in [0, 1]
        decides = "" if v["diff"] == 0 else (judge.SUPPORTED if (v["diff"] > 0) == (expect == ">")
                                             else judge.CONTRADICTED)
        return judge.Verdict(
            name=v["name"], expect=expect, reading=v["reading"], n=n, mean_a=v["mean_a"], mean_b=v["mean_b"],
            diff=v["diff"], low=v["low"], high=v["high"], margin=v["margin"], poi=v["poi"], poi_low=v["poi_low"],
            poi_high=v["poi_high"], p=math.nan, p_bounds=(0.0, 1.0), decides=decides, p_flip=v["p"],
            decides_flip=decides, flip_method=kept_method, flip_floor=kept_floor,
            note="the folder keeps no per-seed values of this statistic: the t test on the mean of the normalised "
                 "differences is not computed")
    norm_a, norm_b, slacks, value_slack = [], [], [], 0.0
    for env in envs:
        a, slack_a, _ = claims_module.kept_group(kept, env, part["a"], claim.statistic)
        b, slack_b, _ = claims_module.kept_group(kept, env, part["b"], claim.statistic)
        every = claims_module.kept_every(kept, env, claim.statistic)
        low, high = float(np.min(every)), float(np.max(every))
        a, b = judge.paired(a, b)
        norm_a.append(judge.normalise(a, (low, high)))
        norm_b.append(judge.normalise(b, (low, high)))
        slacks.append(claims_module.normalised_slack(a - b, slack_a + slack_b, high - low, 2 * slack_a))
        # a normalised value (x − low) / (high − low) in [0, 1], with x, low within ± slack_a and the span ± 2 slack_a
        value_slack = max(value_slack, 4 * slack_a / (high - low - 2 * slack_a) if high - low > 2 * slack_a
                          else math.inf)
    slack = np.concatenate(slacks)
    if len(slack) != n:
        raise ValueError(f"{v['name']}: {n} pairs in claims.json, {len(slack)} in table.csv")
    iqm_diff = float(judge.iqm(np.concatenate(norm_a)) - judge.iqm(np.concatenate(norm_b)))
    _check(f"{v['name']}: IQM difference", v["diff"], iqm_diff, 2 * value_slack)  # each order statistic moves ≤ it
    kept = (v["p"], kept_method) if expect != "≈" else None
    again = judge.across_normalised(v["name"], norm_a, norm_b, expect, envs, slack=slack, kept_label_swaps=kept)
    # the numbers shown are those kept, of the runs' exact values (the IQM, its bootstrap interval and the paired
    # probability of improvement); mean_d and sd, which the tests see, come from the table
    kept_numbers = {k: v[k] for k in ("mean_a", "mean_b", "diff", "low", "high", "poi", "poi_low", "poi_high")}
    again = dataclasses.replace(again, reading=v["reading"], note=REREAD, verdict=judge.PENDING, **kept_numbers)
    if expect == "≈":  # the kept p is the exact t test (TOST) on the mean of the normalised differences
        again = dataclasses.replace(again, p=v["p"], decides=v["decides"], p_bounds=())
    else:
        again = dataclasses.replace(again, flip_floor=kept_floor)
    return again


def _pending_again(claim: claims_module.Claim, part: dict, kept: claims_module.Kept) -> judge.Verdict:
    v = part["verdict"]
    if "p_flip" in v:  # kept by this judge: only Holm's correction and the verdicts are worked out again
        judged = _verdict(v)
        if not judged.verdict_t:  # no hypothesis: not measurable, reported or untestable
            return judged
        return dataclasses.replace(judged, verdict=judge.PENDING, verdict_t="", verdict_flip="")
    if v["verdict"] in (judge.NOT_MEASURABLE, judge.REPORTED) or not math.isfinite(v["p"]):
        return _verdict(v)
    return (_across_again if claim.across else _per_env_again)(claim, part, kept)


def kept_from_table(folder: Path) -> claims_module.Kept:
    """What the folder's table.csv keeps per env and config for the claims built on final returns: the per-seed
    finals (rounded to 0.1), the episodes per seed (budget_episodes, or episodes_reached where fewer; without the
    columns, the thesis's budget times scales.json's fraction) and the wall seconds per env step."""
    finals, episodes, costs = {}, {}, {}
    scales = json.loads((folder / "scales.json").read_text()) if (folder / "scales.json").is_file() else {}
    path = folder / "table.csv"
    if path.is_file():
        with path.open() as f:
            for row in csv.DictReader(f):
                env, label = row["env"], row["config"]
                per_seed = np.array(row["per_seed"].split(), float)
                finals.setdefault(env, {})[label] = per_seed
                held = [int(float(row[k])) for k in ("budget_episodes", "episodes_reached") if row.get(k)]
                if not held and env in scales:
                    held = [max(1, round(thesis.episodes(env) * scales[env]))]
                if held:
                    episodes[env] = min(episodes.get(env, min(held)), min(held))
                if row.get("wall_seconds") and row.get("env_steps_per_seed"):
                    steps = float(row["env_steps_per_seed"]) * len(per_seed)
                    costs.setdefault(env, {})[label] = float(row["wall_seconds"]) / steps if steps > 0 else math.nan
    return claims_module.Kept(finals, {}, episodes, costs, slack=TABLE_ROUNDING, note=REREAD)


DEFINITION = ("envs", "pairs", "expect", "statistic", "window", "across", "each_config", "margin", "margin_of_return",
              "versus")


def _same(kept: claims_module.Claim, current: claims_module.Claim, fields=DEFINITION) -> bool:
    return all(getattr(kept, f) == getattr(current, f) for f in fields)


def _parts_again(claim: claims_module.Claim, kept_claim: claims_module.Claim | None, kept_parts: list[dict],
                 kept: claims_module.Kept) -> list[claims_module.Part]:
    """A claim's parts, pending: the kept ones where the claim compares what it compared when the folder was
    judged, those of envs it no longer names left out; the others built from the table's finals."""
    def again(parts):
        return [claims_module.Part(p["claim"], p["env"], p["a"], p["b"], _pending_again(kept_claim, p, kept),
                                   tuple(p.get("envs", ()))) for p in parts]

    if kept_claim is not None and _same(kept_claim, claim):
        return again(kept_parts)
    if (kept_claim is not None and not claim.pooled and not kept_claim.pooled
            and _same(kept_claim, claim, tuple(f for f in DEFINITION if f != "envs"))):
        parts = again([p for p in kept_parts if p["env"] in claim.envs])
        new = tuple(e for e in claim.envs if e not in kept_claim.envs)
        return parts + (claims_module.finals_parts(dataclasses.replace(claim, envs=new), kept) if new else [])
    return claims_module.finals_parts(claim, kept)


def rejudge(folder: Path) -> list[claims_module.Result]:
    """Judge the claims of a figure folder again from the per-seed values it keeps, and write its claims.json and
    claims.md (the title and budget lines of claims.md kept).

    The claims are those experiments/claims.py declares now for the folder's figure: a claim that compares what it
    compared when the folder was judged keeps its parts (judged again); one whose comparisons changed, or that is
    new, is built from the table's per-seed finals (`claims.finals_parts`); a kept claim that claims.py does not
    declare at all is judged again as kept. Then `claims.apply_rules` (the env's floor, the episodes a sentence
    speaks of) and the claim-level rule for envs the folder did not run (`claims.judge_parts`)."""
    kept_results = json.loads((folder / "claims.json").read_text())
    kept = kept_from_table(folder)
    match = re.fullmatch(r"(.+?)(?:_(\d+)seeds)?", folder.name)
    declared = claims_module.for_figure(match[1]) if match else []
    by_id = {c.id: c for c in claims_module.CLAIMS}
    scales = folder / "scales.json"
    envs_run = set(json.loads(scales.read_text())) if scales.is_file() else set(kept.finals)
    found, pending = [], {}
    for result in kept_results:
        kept_claim = _claim(result["claim"])
        claim = by_id.get(kept_claim.id, kept_claim)
        if claim.id in by_id and claim not in declared:
            continue  # no longer a claim of this figure
        found.append(claim)
        pending[claim.id] = claims_module.apply_rules(
            claim, _parts_again(claim, kept_claim, result["parts"], kept), kept)
    for claim in declared:
        if claim.id not in pending and claim.window == "final" and claim.statistic in ("return", "spread", "cost"):
            found.append(claim)
            pending[claim.id] = claims_module.apply_rules(claim, claims_module.finals_parts(claim, kept), kept)
    results = claims_module.judge_parts(found, pending, envs_run)
    header = "\n\n".join((folder / "claims.md").read_text().split("\n\n")[:2]) + "\n\n" \
        if (folder / "claims.md").is_file() else ""
    (folder / "claims.md").write_text(header + claims_module.markdown(results, pairing(kept.finals)))
    (folder / "claims.json").write_text(json.dumps([dataclasses.asdict(r) for r in results], indent=1,
                                                   default=float))
    return results


# --- the summary ---------------------------------------------------------------------------------------------


def summary(out: Path) -> str:
    from possjax.experiments.reproduce import FIGURES

    rows = ["| claim | thesis (section) | figure | judged in | budget, episodes per seed | verdict (seeds) "
            "| decided by | on seeds 0–2 alone (a subset of the same runs, not a replication) |",
            "|---|---|---|---|---|---|---|---|"]
    tally: dict[str, int] = {}
    correlations = []
    for name, by_seeds in figure_folders(out).items():
        if FIGURES[name].beyond:  # its claims are possjax's hypotheses, not the thesis's
            continue
        # per seed count, claim id -> its result in that folder's claims.json
        results = {n: {r["claim"]["id"]: r for r in json.loads((folder / "claims.json").read_text())}
                   for n, folder in by_seeds.items()}
        three = results.get(thesis.SEEDS, {})
        for claim_id in results[max(by_seeds)]:
            # the verdict of the largest seed set that ran the claim (a smaller set may hold more of its envs)
            ran = [n for n in sorted(by_seeds, reverse=True)
                   if claim_id in results[n] and results[n][claim_id]["verdict"] != claims_module.NOT_RUN]
            most = ran[0] if ran else max(by_seeds)
            r = results[most][claim_id]
            c = r["claim"]
            other = "(the same)" if most == thesis.SEEDS else three.get(claim_id, {}).get("verdict", "–")
            by = (claims_module.tests_text(r["verdict_t"], r["verdict_flip"])
                  if r.get("verdict_t") and r["verdict"] not in (claims_module.NOT_RUN, judge.REPORTED) else "–")
            tally[r["verdict"]] = tally.get(r["verdict"], 0) + 1
            rows.append(f"| [{claim_id}]({by_seeds[most].name}/claims.md#{claim_id}) | “{c['quote']}” ({c['section']}) "
                        f"| {name} | {judged_in(r)} | {budget_text(by_seeds[most])} | **{r['verdict']}** ({most}) "
                        f"| {by} | {other} |")
        for n, folder in sorted(by_seeds.items()):
            finals = table_finals(folder)
            for env, rho in pairing(finals).items():
                correlations.append(f"| {folder.name} | {env} | {n} | {len(finals[env])} | "
                                    + ("–" if not math.isfinite(rho) else f"{rho:+.3f}") + " |")
    counted = ", ".join(f"{tally[v]} {v}" for v in claims_module.VERDICTS if v in tally)
    text = "\n".join(rows) + "\n"
    text += f"\n{sum(tally.values())} verdicts: {counted}.\n"
    text += ("\n## Pairing\n\nSeeds are paired across configs (seed i of every config has the same key). Pairing "
             "narrows the spread of a difference only as far as the two configs' per-seed results are correlated: "
             "Var(A − B) = Var A + Var B − 2ρ SD_A SD_B. Measured: per figure folder and env, the mean over pairs "
             "of configs of the correlation across seeds of their per-seed final returns (table.csv).\n\n"
             "| folder | env | seeds | configs | mean correlation |\n|---|---|---|---|---|\n"
             + "\n".join(correlations) + "\n")
    return text


def main(argv: list[str]) -> None:
    args = dict(a.split("=", 1) for a in argv)
    unknown = set(args) - {"out", "to"}
    if unknown:
        raise SystemExit(f"error: unknown argument(s) {', '.join(sorted(unknown))} (out=, to=)")
    out, to = Path(args.get("out", "reproduce")), Path(args.get("to", "reports"))
    if not out.is_dir():
        raise SystemExit(f"error: {out} is not a reproduce folder")
    for by_seeds in figure_folders(out).values():
        for folder in by_seeds.values():
            target = to / folder.name
            target.mkdir(parents=True, exist_ok=True)
            for item in COPIED:
                if (folder / item).is_file():
                    shutil.copy2(folder / item, target / item)
            for png in folder.glob("*.png"):
                shutil.copy2(png, target / png.name)
    # every figure folder `to` holds, also those copied there by earlier reproductions
    for by_seeds in figure_folders(to).values():
        for folder in by_seeds.values():
            rejudge(folder)
    (to / "summary.md").write_text("# Each thesis claim and its verdict\n\n" + summary(to))
    print(f"{to / 'summary.md'} written")


if __name__ == "__main__":
    main(sys.argv[1:])
