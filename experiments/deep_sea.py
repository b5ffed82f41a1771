"""bsuite's DeepSea protocols and their scorer: `python -m experiments.reproduce deep_sea [seeds=N] [scale=X]
[sizes=..]`, and `deep_sea_stochastic` with the same options.

The protocol is bsuite 0.3.6's (its modules `bsuite.experiments.deep_sea.sweep` and `.analysis`), written
here in possjax's own code:

- sizes N = 10, 12, ..., 50 (21 settings), each for 10,000 episodes, the action mapping of mapping seed 42;
- an episode is *bad* when the agent moves left on the diagonal (the one path to the treasure). In the
  deterministic DeepSea that is exactly an episode that misses the treasure: its return is at most 0 where a
  good one's is 0.99, so `bad_episodes` reads it from the returns (tests/test_deep_sea_protocol.py checks
  this against bsuite's own `total_bad_episodes`);
- bsuite logs an episode only at 10^k × (1, 1.2, 1.4, 1.7, 2, 2.5, 3, 4, 5, 6, 7, 8, 9) (`LOG_RATIOS`). A size
  is *solved* at the first logged episode e at which the bad episodes so far are under 90 % of e;
- a solved size *beats dithering* when e < 2^N + 100: ε-greedy needs about 2^N episodes;
- the score is the fraction of the 21 sizes that beat dithering.

`deep_sea_stochastic` is bsuite's sweep of the same name (`bsuite.experiments.deep_sea_stochastic`): the same
21 sizes, mapping seed and 10,000 episodes, on the env whose right move fails with probability 1/N and whose
last row pays N(0, 1) noise in its two corner cells. Its analysis differs in two places (`STOCHASTIC`): a size
is solved only at a logged episode from the 100th on, and only when the bad episodes so far are under 80 % of
it, so that a few lucky episodes (a failed right move is not a bad one) do not count as solving it; the score
rule (2^N + 100, the fraction of sizes) is deep_sea's. Its bad episodes cannot be read from the returns (the
noise blurs them, and a failed right move leaves the diagonal without being bad), so they are the env's own
flag, which the run logs once per episode (metrics.csv's `bad_episode`, `possjax.envs.deep_sea`).

bsuite runs one seed per size; here each size runs `seeds` seeds (the seeds of one run), each scored on its
own, and the report gives each agent's score per seed. bsuite's analysis itself no longer runs on pandas 2
(it calls `Series.append`), so the scorer is tested on hand-computed cases.

Every agent trains with its possjax defaults (the thesis's settings) and `algo.lazy_rows=true`, which trains
the first layer on the rows a batch reads (`possjax.lazy_rows`): one setting for the thesis's agents, so their
comparison is fair. Bootstrapped DQN with prior functions (`algo=boot_dqn`) runs at bsuite's settings for it (a
50-50 MLP, 20 members, an update every step), so that it is the baseline bsuite published; its possibilistic
variant differs from it only in the weights.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from possjax.experiments import judge, reproduce
from possjax.experiments.reproduce import Curve

SIZES = tuple(range(10, 51, 2))
EPISODES = 10_000
LOG_RATIOS = (1.0, 1.2, 1.4, 1.7, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)
SOLVED_BAD_FRACTION = 0.9  # analysis.find_solution's thresh
FORGIVENESS = 100  # analysis.score: solved before episode 2^N + 100
GOOD_RETURN = 0.5  # a good episode returns 1 - 0.01, a bad one at most 0


@dataclasses.dataclass(frozen=True)
class SolvedRule:
    """When a size is solved: at a logged episode e >= `first_episode` whose bad episodes so far are < `fraction` e."""

    fraction: float
    first_episode: int = 1
    logged_flag: bool = False  # the bad episodes: the env's flag logged per episode (true), or read off the returns


DETERMINISTIC = SolvedRule(SOLVED_BAD_FRACTION)
# deep_sea_stochastic's analysis.find_solution: rows before episode 100 dropped, thresh 0.8.
STOCHASTIC = SolvedRule(0.8, first_episode=100, logged_flag=True)
PROTOCOLS = {"deep_sea": DETERMINISTIC, "deep_sea_stochastic": STOCHASTIC}  # protocol (and env) name -> its rule

DQN = Curve("DQN", ("algo=dqn",))
# Bootstrapped DQN with randomized prior functions at bsuite's own settings (possjax.agents.ensemble.BootDQNConfig).
BOOT_DQN = Curve("Boot DQN + prior", ("algo=boot_dqn",))
BASELINES = ((DQN, "ε-greedy DQN"), (BOOT_DQN, "Bootstrapped DQN with prior functions"))
POSSIBILISTIC = (
    Curve("MV-PDQN mev", ("algo=pdqn", "algo.action_selection=mev")),
    reproduce.ensemble("independent", "bayes", "mev"),
    reproduce.ensemble("conservative", "bayes", "mev"),
    reproduce.MV_ENSEMBLE,
    # The prior functions with possibility weights: Bayes-updated weights, the acting member drawn ∝ p.
    Curve("Boot DQN + prior, bayes", ("algo=boot_dqn", "algo.possibility_update=bayes")),
)
AGENTS = (DQN, BOOT_DQN, *POSSIBILISTIC)
# Declared before any full-protocol run: each possibilistic agent's bsuite score above each baseline's, paired
# by seed, one Holm family per report. Judged only where both agents ran every size of the protocol.
HYPOTHESES = tuple((f"{agent.label} explores more efficiently than {name}", agent.label, base.label, ">")
                   for base, name in BASELINES for agent in POSSIBILISTIC)


@dataclasses.dataclass(frozen=True)
class Hypothesis:
    """A declared comparison of two agents' per-seed scores, paired by seed. `drop`: the scores compared are each
    seed's deep_sea_stochastic score minus its deep_sea score (both protocols run on the same seeds and sizes)."""

    name: str
    a: str
    b: str
    expect: str
    drop: bool = False


# Declared before any deep_sea_stochastic run, its report's one Holm family: MV-PDQN's optimism over-explores
# where the noise is aleatoric. Its variance head learns the N(0, 1) reward noise of the last row's corners, which
# no amount of exploring removes; acting optimistically on it would pull MV-PDQN towards those cells (the bottom
# left one is where a left-moving agent ends) instead of down the diagonal. ε-greedy DQN explores the same way
# with noise or without, so it is the control: (1) MV-PDQN mev scores below DQN on deep_sea_stochastic; (2) its
# score falls further than DQN's from deep_sea to deep_sea_stochastic. (1) alone would also hold if MV-PDQN were
# simply the weaker agent on DeepSea; (2), a difference of differences, holds only if the noise costs it more than
# it costs DQN. Judged only where every size was run (both protocols for (2)).
STOCHASTIC_HYPOTHESES = (
    Hypothesis("MV-PDQN mev's optimism over-explores where the noise is aleatoric: its deep_sea_stochastic score "
               "is below ε-greedy DQN's", POSSIBILISTIC[0].label, DQN.label, "<"),
    Hypothesis("MV-PDQN mev's optimism over-explores where the noise is aleatoric: its score falls further than "
               "ε-greedy DQN's from deep_sea to deep_sea_stochastic", POSSIBILISTIC[0].label, DQN.label, "<",
               drop=True),
)


def is_logged(episode: np.ndarray) -> np.ndarray:
    """Whether bsuite logs each episode (numbered from 1): 10^k times one of `LOG_RATIOS`, in float arithmetic as
    bsuite computes it."""
    episode = np.asarray(episode)
    exponent = np.floor(np.log10(np.maximum(1, episode)))
    special = 10.0 ** exponent[..., None] * np.asarray(LOG_RATIOS)
    return np.any(episode[..., None] == special, axis=-1)


def bad_episodes(returns: np.ndarray) -> np.ndarray:
    """Which episodes of the deterministic DeepSea were bad (missed the treasure), from their returns."""
    return np.asarray(returns) < GOOD_RETURN


def solved_episode(bad: np.ndarray, episodes: int = EPISODES, rule: SolvedRule = DETERMINISTIC) -> int | None:
    """The first logged episode (of the first `episodes`, from `rule.first_episode` on) at which the bad episodes so
    far are under `rule.fraction` of it (deep_sea: 90 %); None if there is none."""
    bad = np.asarray(bad, bool)[:episodes]
    episode = np.arange(1, len(bad) + 1)
    below = is_logged(episode) & (episode >= rule.first_episode) & (np.cumsum(bad) / episode < rule.fraction)
    return int(episode[below][0]) if below.any() else None


def logged_bad_episodes(run_dir: Path, budget: int, seeds: int) -> list[np.ndarray]:
    """Per seed, the bad-episode flag its run logged for each of its first `budget` episodes (metrics.csv's
    `bad_episode`, which deep_sea_stochastic declares)."""
    from possjax.experiments.plot import read_csv

    rows = read_csv(Path(run_dir) / "metrics.csv")
    if "bad_episode" not in rows:
        raise ValueError(f"{run_dir}/metrics.csv has no bad_episode column: its env does not log bsuite's "
                         "bad-episode flag (env=deep_sea_stochastic does).")
    return [rows["bad_episode"][rows["seed"] == s][:budget].astype(bool) for s in range(seeds)]


def beats_dither(size: int, solved: int | None) -> bool:
    return solved is not None and solved < 2 ** size + FORGIVENESS


def score(solved: dict[int, int | None]) -> float:
    """The fraction of sizes (keys) solved before 2^N + 100 episodes: bsuite's deep_sea score."""
    return float(np.mean([beats_dither(size, e) for size, e in solved.items()]))


def curve(agent: Curve, size: int) -> Curve:
    """One agent at one size: its own config folder (`<agent>_N=<size>`)."""
    return Curve(f"{agent.label} N={size}", (*agent.overrides, f"env.size={size}", "algo.lazy_rows=true"))


def episodes_for(scale: float) -> int:
    return max(1, math.ceil(EPISODES * scale))


SEGMENTS = (1_000, 2_500)  # episodes after which a run stops if every seed has solved its size


def budgets(episodes: int) -> tuple[int, ...]:
    """The segments a run is trained in: it stops after the first one in which every seed solved, since later
    episodes cannot move a first solved episode (nor the score); else it trains on to the protocol's budget."""
    return (*(b for b in SEGMENTS if b < episodes), episodes)


def solved_in(run_dir: Path, name: str, agent: Curve, budget: int, seeds: int) -> list[int | None]:
    """Per seed, the episode at which the run solved its size within its first `budget` episodes."""
    rule = PROTOCOLS[name]
    if rule.logged_flag:
        return [solved_episode(bad, budget, rule) for bad in logged_bad_episodes(run_dir, budget, seeds)]
    data = reproduce.load_run_data(run_dir, name, agent.label, budget, seeds)
    return [solved_episode(bad_episodes(r), budget, rule) for r in data.returns]


def finished_run(out: Path, name: str, agent: Curve, size: int, episodes: int, seeds: int):
    """(run, budget it was scored on, solved episode per seed) of a finished protocol run, or None: a run that
    holds the whole budget, or one stopped after a segment in which every seed solved."""
    for budget in reversed(budgets(episodes)):
        run_dir = reproduce.complete_run(out, name, curve(agent, size), budget, seeds)
        if run_dir is None:
            continue
        solved = solved_in(run_dir, name, agent, budget, seeds)
        if budget == episodes or all(e is not None for e in solved):
            return run_dir, budget, solved
    return None


def run(name: str, out: Path, scale: float = 1.0, seeds: int = 3, sizes=SIZES, agents=AGENTS, log=print,
        extra: tuple[str, ...] = ()) -> Path:
    """Every agent at every size, each run reused, resumed or started as `reproduce.ensure_run` does, segment by
    segment (`budgets`); then the scores, the table and the figure in `<out>/<name>[_<seeds>seeds]/`."""
    out, episodes = Path(out), episodes_for(scale)
    for size in sizes:
        for agent in agents:
            if finished_run(out, name, agent, size, episodes, seeds) is not None:
                continue
            for budget in budgets(episodes):
                run_dir = reproduce.ensure_run(out, name, curve(agent, size), budget, log=log, extra=extra,
                                               seeds=seeds)
                if all(e is not None for e in solved_in(run_dir, name, agent, budget, seeds)):
                    log(f"[{name} / {curve(agent, size).label}] every seed solved within {budget:,} episodes")
                    break
    return render(name, out, episodes, seeds, sizes, agents)


def finished_runs(name: str, out: Path, episodes: int, seeds: int, sizes, agents) -> dict:
    """{agent label: {size: `finished_run`'s (run, budget, solved per seed)}} for the finished runs there are (a
    size without one: absent)."""
    found = {}
    for agent in agents:
        for size in sizes:
            run = finished_run(out, name, agent, size, episodes, seeds)
            if run is not None:
                found.setdefault(agent.label, {})[size] = run
    return found


def seed_scores(per_size: dict[int, list], seeds: int) -> np.ndarray:
    """Each seed's bsuite score over the sizes run."""
    return np.array([score({s: v[i] for s, v in per_size.items()}) for i in range(seeds)])


def hypotheses_of(name: str) -> tuple[Hypothesis, ...]:
    """The declared family of protocol `name`'s report."""
    if name == "deep_sea_stochastic":
        return STOCHASTIC_HYPOTHESES
    return tuple(Hypothesis(*h) for h in HYPOTHESES)


def verdicts(table: dict, seeds: int, sizes, hypotheses=None, deterministic: dict | None = None) -> list:
    """The declared hypotheses (default: deep_sea's), judged (paired t and sign-flip tests, each Holm-corrected
    over the family) where both agents ran every size; else not measurable, and no hypothesis of the family. A
    `drop` hypothesis also needs both agents' deep_sea runs at every size (`deterministic`, the same seeds)."""
    found = []
    for h in hypotheses_of("deep_sea") if hypotheses is None else hypotheses:
        name, a, b, expect = h.name, h.a, h.b, h.expect
        missing = [label for label in (a, b) if len(table.get(label, {})) < len(sizes)]
        if h.drop:
            missing += [f"{label} (deep_sea)" for label in (a, b)
                        if len((deterministic or {}).get(label, {})) < len(sizes)]
        if missing:
            found.append(judge.compare(name, np.full(seeds, np.nan), np.full(seeds, np.nan), expect,
                                       reason=f"not every size run for {', '.join(missing)}"))
            continue
        va, vb = seed_scores(table[a], seeds), seed_scores(table[b], seeds)
        reading = "bsuite score per seed, paired by seed"
        if h.drop:
            va, vb = va - seed_scores(deterministic[a], seeds), vb - seed_scores(deterministic[b], seeds)
            reading = "deep_sea_stochastic minus deep_sea score per seed, paired by seed"
        verdict = judge.compare(name, va, vb, expect, reading=reading)
        _, poi = judge.stratified_bootstrap([va], [vb])
        found.append(dataclasses.replace(verdict, poi=judge.probability_of_improvement([va], [vb]),
                                         poi_low=float(np.percentile(poi, 2.5)),
                                         poi_high=float(np.percentile(poi, 97.5))))
    return judge.judge(found)


def solved_table(runs: dict) -> dict:
    """{agent label: {size: solved episode per seed}} of `finished_runs`'s runs."""
    return {label: {size: solved for size, (_, _, solved) in per_size.items()} for label, per_size in runs.items()}


def render(name: str, out: Path, episodes: int, seeds: int, sizes=SIZES, agents=AGENTS) -> Path:
    folder = out / (name if seeds == 3 else f"{name}_{seeds}seeds")
    folder.mkdir(parents=True, exist_ok=True)
    runs = finished_runs(name, out, episodes, seeds, sizes, agents)
    table = solved_table(runs)
    hypotheses, deterministic = hypotheses_of(name), None
    if any(h.drop for h in hypotheses):  # the deep_sea runs of the same out, seeds and budget, where there are some
        labels = {h.a for h in hypotheses} | {h.b for h in hypotheses}
        det_runs = finished_runs("deep_sea", out, episodes, seeds, sizes, [a for a in agents if a.label in labels])
        deterministic = solved_table(det_runs)
    rule = PROTOCOLS[name]
    share = f"{rule.fraction * 100:.0f} %"
    when = (f"at the first logged episode at which under {share} of the episodes so far were bad"
            if rule.first_episode <= 1 else
            f"at the first logged episode from episode {rule.first_episode} on at which under {share} of "
            "the episodes so far were bad (the bad episodes: the env's own flag, logged per episode)")
    (folder / "solved.json").write_text(json.dumps({a: {str(s): v for s, v in t.items()} for a, t in table.items()},
                                                   indent=1))
    lines = [f"# bsuite's DeepSea protocol: {name}", "",
             f"Sizes {', '.join(map(str, sizes))}; {episodes:,} episodes per size and seed; {seeds} seeds. A size is "
             f"solved {when}, and beats "
             "dithering when that is before 2^N + 100 (experiments/deep_sea.py). The score is the fraction of the "
             "sizes run that beat dithering; bsuite's own score is over all 21.", "",
             "| agent | sizes run | score per seed | mean score [95 % bootstrap CI] | wall time | env steps |",
             "|---|---|---|---|---|---|"]
    for agent in agents:
        if agent.label not in table:
            continue
        per_size = table[agent.label]
        scores = seed_scores(per_size, seeds)
        low, high = reproduce.bootstrap_band(scores, reps=judge.BOOTSTRAP_REPS)
        wall = sum(reproduce.wall_seconds(run_dir.parent) for run_dir, _, _ in runs[agent.label].values())
        steps = sum(seeds * s * budget for s, (_, budget, _) in runs[agent.label].items())
        lines.append(f"| {agent.label} | {len(per_size)} of {len(sizes)} | {' '.join(f'{x:.2f}' for x in scores)} "
                     f"| {scores.mean():.2f} [{low:.2f}, {high:.2f}] | {wall:,.0f} s | {steps:,} |")
    lines += ["", "Wall time: the runs' own (reproduce's wall.json), compile included. Env steps: episodes × N per "
              "size and seed, of the episodes trained: a run stops after the first of "
              f"{', '.join(f'{b:,}' for b in SEGMENTS)} episodes by which every seed has solved its size (what "
              "follows cannot change a first solved episode), else it trains the whole budget.", "",
              "| hypothesis | n | mean A − B [95 % t CI] | P(A > B) [95 % CI] | t test p (Holm) | sign-flip p (Holm) "
              "| verdict |", "|---|---|---|---|---|---|---|"]
    for v in verdicts(table, seeds, sizes, hypotheses, deterministic):
        if v.reason:
            lines.append(f"| {v.name} | | | | | | not measurable: {v.reason} |")
            continue
        lines.append(f"| {v.name} | {v.n} | {v.diff:+.2f} [{v.low:+.2f}, {v.high:+.2f}] | {v.poi:.2f} "
                     f"[{v.poi_low:.2f}, {v.poi_high:.2f}] | {v.p:.3g} ({v.p_adj:.3g}) | {v.p_flip:.3g} "
                     f"({v.p_flip_adj:.3g}) | {v.verdict} |")
    labels = list(table)
    lines += ["", "Solved episode per seed (– : not solved in the budget; empty: not run yet):", "",
              "| N | 2^N + 100 | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]
    for size in sizes:
        cells = [" ".join("–" if e is None else str(e) for e in table[label][size]) if size in table[label] else ""
                 for label in labels]
        lines.append(f"| {size} | {2 ** size + FORGIVENESS:,} | " + " | ".join(cells) + " |")
    (folder / "scores.md").write_text("\n".join(lines) + "\n")
    draw(table, sizes, episodes, folder / f"{name}.png", name)
    return folder


def draw(table: dict, sizes, episodes: int, path: Path, name: str) -> None:
    """Solved episode against size per agent (median over seeds; unsolved seeds drawn at the budget), with 2^N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(sizes, [2.0 ** s for s in sizes], "k--", lw=1, label="2^N (dithering)")
    for label, per_size in table.items():
        xs = sorted(per_size)
        ys = [np.median([episodes if e is None else e for e in per_size[s]]) for s in xs]
        ax.plot(xs, ys, marker="o", lw=1.2, label=label)
    ax.axhline(episodes, color="grey", lw=0.8, ls=":")
    ax.set(yscale="log", xlabel="size N", ylabel="episode solved (median over seeds)", title=f"{name}: bsuite protocol",
           ylim=(1, episodes * 3))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
