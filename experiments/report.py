"""The reproduction's summary: `python -m experiments.report [out=reproduce] [to=reports]`.

Copies every figure folder that `experiments.reproduce` wrote under `out` (figure, table, claims; the 3-seed
folders and the `_<N>seeds` ones) to `to`, and writes `to/summary.md` from every figure folder `to` then holds,
those of earlier reproductions too: one row per thesis claim and figure, with its verdict from the largest seed set
that ran the claim (a smaller set may cover more of its envs), the budget it was judged at (a fraction of the
thesis's is marked), and the verdict on the thesis's 3 seeds beside it. The beyond-the-thesis figures are copied
and left out of the summary: their claims are possjax's hypotheses, not the thesis's.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

from possjax.experiments import thesis

COPIED = ("table.md", "table.csv", "claims.md", "claims.json", "scales.json")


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
    declared, across = result["claim"]["envs"], result["claim"]["across"]
    # across envs, a part names the envs that had runs (a claims.json written before parts did: all declared ones)
    covered = (p.get("envs") or declared if across else [p["env"]] for p in result["parts"])
    judged = list(dict.fromkeys(e for envs in covered for e in envs))
    missing = [e for e in declared if e not in judged]
    if not judged:
        return f"not run: {', '.join(missing)}" if missing else ""
    return ("across " if across else "") + ", ".join(judged) + (f" (not run: {', '.join(missing)})" if missing else "")


def summary(out: Path) -> str:
    from possjax.experiments.reproduce import FIGURES

    rows = ["| claim | thesis (section) | figure | judged in | budget, episodes per seed | verdict (seeds) "
            "| on the thesis's 3 seeds |", "|---|---|---|---|---|---|---|"]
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
                   if claim_id in results[n] and results[n][claim_id]["verdict"] != "not run"]
            most = ran[0] if ran else max(by_seeds)
            r = results[most][claim_id]
            c = r["claim"]
            other = "(the same)" if most == thesis.SEEDS else three.get(claim_id, {}).get("verdict", "–")
            rows.append(f"| [{claim_id}]({by_seeds[most].name}/claims.md#{claim_id}) | “{c['quote']}” ({c['section']}) "
                        f"| {name} | {judged_in(r)} | {budget_text(by_seeds[most])} | **{r['verdict']}** ({most}) "
                        f"| {other} |")
    return "\n".join(rows) + "\n"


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
    (to / "summary.md").write_text("# Each thesis claim and its verdict\n\n" + summary(to))
    print(f"{to / 'summary.md'} written")


if __name__ == "__main__":
    main(sys.argv[1:])
