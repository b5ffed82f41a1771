"""Collapsed seeds and their diagnostics: `python -m experiments.collapse RUN_DIR [RUN_DIR ...] [--out DIR]`.

A seed has collapsed when the mean return of its last 20 training episodes is
below what the zero-action policy (a ≡ 0 from the env's reset distribution) gets
in the same env: it learned something worse than doing nothing. That return is
measured here by a pure env rollout (`--zero-action-episodes`, 32; for MuJoCo
envs one MJX compile) unless `--threshold` gives it.

Per run it writes `<out>/<run name>.png`: the training return and the
diagnostics of updates.csv (see `possjax.agents.ddpg` and
`possjax.agents.model_based`: actor saturation, critic Q against the observed
return, the models' held-out errors, imagined-target gap and imagined falls), one
line per seed, collapsed seeds drawn thick. It prints (and writes `<out>/table.md`)
the collapse rate and the final return per run, mean ± std over seeds. A run
still in progress counts its episodes so far, and says so.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from possjax.experiments.plot import find_runs, labels, moving_average, read_csv  # noqa: E402

LAST = 20  # episodes in a seed's final return
PANELS = [  # (title, [(updates.csv column, line style)])
    ("actor saturation (fraction within 1% of a bound)", [("actor_saturation", "-")]),
    ("critic Q − observed return (overestimation)", [("overestimation", "-")]),
    ("state model: held-out one-step MSE", [("model_error", "-")]),
    ("reward model: held-out MSE", [("reward_error", "-")]),
    ("imagined optimistic − real target", [("target_gap", "-")]),
    ("imagined successors that fall (solid);\nmaximising successor falls (dashed)",
     [("imagined_terminal", "-"), ("argmax_terminal", "--")]),
]


def zero_action_return(env_name: str, episodes: int = 32) -> float:
    """Mean undiscounted return of a ≡ 0 over `episodes` resets (keys split from PRNGKey(0))."""
    import jax
    import jax.numpy as jnp

    from possjax import envs

    env, params = envs.make(env_name)

    def episode(key):
        _, state = env.reset(key, params)

        def body(carry, _):
            state, total, running = carry
            _, state, reward, terminated, truncated, _ = env.step(key, state, jnp.zeros(env.spec.action_dim), params)
            return (state, total + jnp.where(running, reward, 0.0), running & ~(terminated | truncated)), None

        (_, total, _), _ = jax.lax.scan(body, (state, jnp.float32(0), jnp.bool_(True)), None,
                                        length=env.spec.max_episode_steps)
        return total

    return float(np.mean(jax.jit(jax.vmap(episode), compiler_options=env.xla_options)(jax.random.split(jax.random.PRNGKey(0), episodes))))


def final_returns(run: Path) -> tuple[np.ndarray, int, bool]:
    """Per seed the mean return of its last LAST episodes, the env steps reached, and whether the run ended."""
    m = read_csv(run / "metrics.csv")
    seeds = np.unique(m["seed"]).astype(int)
    finals = np.array([np.mean(m["episode_return"][m["seed"] == s][-LAST:]) for s in seeds])
    summary = run / "summary.json"
    if summary.is_file():
        return finals, int(json.loads(summary.read_text())["env_steps_per_seed"]), True
    u = run / "updates.csv"
    step = int(read_csv(u)["step"].max()) if u.is_file() else int(m["step"].max())
    return finals, step, False


def figure(run: Path, label: str, threshold: float, collapsed: np.ndarray, out: Path) -> None:
    m, u = read_csv(run / "metrics.csv"), read_csv(run / "updates.csv")
    panels = [(t, cols) for t, cols in PANELS if any(c in u for c, _ in cols)]
    fig, axes = plt.subplots(1 + (len(panels) + 1) // 2, 2, figsize=(13, 3.2 * (1 + (len(panels) + 1) // 2)),
                             squeeze=False)
    axes = axes.ravel()
    seeds = np.unique(m["seed"]).astype(int)
    colours = {s: plt.cm.tab10(i % 10) for i, s in enumerate(seeds)}
    width = {s: 2.2 if collapsed[i] else 0.9 for i, s in enumerate(seeds)}  # collapsed seeds drawn thick
    ax = axes[0]
    for s in seeds:
        mine = m["seed"] == s
        ax.plot(m["step"][mine], moving_average(m["episode_return"][mine], LAST), color=colours[s], lw=width[s],
                label=f"seed {s}" + (" (collapsed)" if collapsed[list(seeds).index(s)] else ""))
    ax.axhline(threshold, color="k", ls=":", lw=1, label=f"zero-action policy {threshold:.1f}")
    ax.set(title=f"{label}: training return ({LAST}-episode mean)", xlabel="env steps per seed")
    ax.legend(fontsize="x-small", ncol=2)
    ax = axes[1]
    for s in seeds:
        mine = m["seed"] == s
        ax.plot(m["step"][mine], moving_average(m["episode_length"][mine], LAST), color=colours[s], lw=width[s])
    ax.set(title=f"episode length ({LAST}-episode mean)", xlabel="env steps per seed", yscale="log")
    for ax, (title, cols) in zip(axes[2:], panels):
        for col, style in cols:
            if col not in u:
                continue
            for s in seeds:
                mine = u["seed"] == s
                ax.plot(u["step"][mine], u[col][mine], style, color=colours[s], lw=width[s])
        ax.set(title=title, xlabel="env steps per seed")
        if cols[0][0] in ("model_error", "reward_error"):
            ax.set_yscale("log")
    for ax in axes[2 + len(panels):]:
        ax.axis("off")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="run directories (or folders of runs)")
    parser.add_argument("--out", default="collapse", help="folder for the figures and table.md (default ./collapse)")
    parser.add_argument("--threshold", type=float, help="the zero-action return (default: measured)")
    parser.add_argument("--zero-action-episodes", type=int, default=32)
    args = parser.parse_args(argv)
    runs = find_runs(args.runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    thresholds: dict[str, float] = {}
    rows = []
    for run, label in zip(runs, labels(runs)):
        env = OmegaConf.load(run / "config.yaml").env.name
        if env not in thresholds:
            thresholds[env] = args.threshold if args.threshold is not None else zero_action_return(
                env, args.zero_action_episodes)
        finals, step, ended = final_returns(run)
        collapsed = finals < thresholds[env]
        figure(run, label, thresholds[env], collapsed, out / f"{run.name}.png")
        rows.append((label, f"{int(collapsed.sum())}/{len(finals)}", f"{finals.mean():.1f} ± {finals.std():.1f}",
                     " ".join(f"{r:.1f}" for r in finals), f"{step:,}" + ("" if ended else " (running)"),
                     f"{thresholds[env]:.1f}"))
    header = ("run", "collapsed seeds", f"return (last {LAST} eps), mean ± std over seeds", "per seed",
              "steps/seed", "zero-action return")
    table = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]
    (out / "table.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
