"""The DeepSea protocol's scorer (experiments/deep_sea.py) against bsuite's own: which episodes are bad (bsuite's
env counts them; the scorer reads them from our env's returns), the episodes bsuite logs, and the solved episode
and score of bsuite's `analysis` on the same data, plus hand-computed cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from possjax import envs
from possjax.experiments import deep_sea

bsuite_deep_sea = pytest.importorskip("bsuite.environments.deep_sea", reason="pip install 'possjax[test]'")


def bsuite_episodes(size: int, episodes: int, p_right: float, seed: int):
    """bsuite's DeepSea played for `episodes` episodes, each step the right move with probability `p_right` (the
    first episode always wrong: its return is 0, the highest a bad one has; the second always right): the actions
    taken and bsuite's total_bad_episodes after each episode."""
    env = bsuite_deep_sea.DeepSea(size=size, mapping_seed=42)
    rng = np.random.default_rng(seed)
    actions, total_bad = [], []
    for episode in range(episodes):
        p = (0.0, 1.0, p_right)[min(episode, 2)]
        env.reset()
        for _ in range(size):
            right = env._action_mapping[env._row, env._column]
            action = right if rng.random() < p else 1 - right
            actions.append(action)
            step = env.step(action)
        assert step.last()
        total_bad.append(env.bsuite_info()["total_bad_episodes"])
    return np.array(actions), np.array(total_bad)


def our_returns(size: int, actions: np.ndarray) -> np.ndarray:
    """Our deep_sea stepped through `actions` (episodes of `size` steps): each episode's return."""
    env, _ = envs.make("deep_sea", size=size)

    def step(state, action):
        _, state, reward, terminated, truncated, _ = env.step(jax.random.PRNGKey(0), state, action)
        return state, (reward, terminated | truncated)

    _, state = env.reset(jax.random.PRNGKey(0))
    rewards, ends = jax.device_get(jax.lax.scan(step, state, jnp.asarray(actions, jnp.int32))[1])
    assert np.array_equal(np.flatnonzero(ends) + 1, np.arange(size, len(actions) + 1, size))
    return rewards.reshape(-1, size).sum(axis=1)


@pytest.mark.parametrize("size,p_right", [(10, 0.97), (14, 0.99)])
def test_bad_episodes_from_our_returns_are_bsuites(size, p_right):
    actions, total_bad = bsuite_episodes(size, 150, p_right, seed=size)
    bad = deep_sea.bad_episodes(our_returns(size, actions))
    np.testing.assert_array_equal(np.cumsum(bad), total_bad)
    assert 0 < bad.sum() < len(bad)  # both kinds of episode occur


def test_logged_episodes_are_bsuites():
    from bsuite.utils.wrappers import _logarithmic_logging

    episode = np.arange(1, 10_001)
    np.testing.assert_array_equal(deep_sea.is_logged(episode), [_logarithmic_logging(int(e)) for e in episode])
    assert list(episode[deep_sea.is_logged(episode)][:14]) == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 14, 17, 20]


def test_solved_episode_hand_computed():
    # 100 bad then good: bad/e < 0.9 from e = 112 on; the first logged episode after that is 120
    assert deep_sea.solved_episode(np.r_[np.ones(100), np.zeros(900)]) == 120
    assert deep_sea.solved_episode(np.zeros(10)) == 1
    assert deep_sea.solved_episode(np.ones(10_000)) is None
    # the budget cuts: solved only at episode 1,200, unseen in the first 1,000
    late = np.r_[np.ones(1_000), np.zeros(9_000)]
    assert deep_sea.solved_episode(late) == 1_200 and deep_sea.solved_episode(late, episodes=1_000) is None
    assert deep_sea.beats_dither(10, 1_123) and not deep_sea.beats_dither(10, 1_124)
    assert not deep_sea.beats_dither(50, None)
    assert deep_sea.score({10: 120, 12: None, 14: 20_000, 16: 1}) == 0.5


def onset_sequences(rng, onsets: dict, bad_after: float) -> dict:
    """Per size, 10,000 episodes: all bad until its onset, then each bad with probability `bad_after`."""
    return {size: np.r_[np.ones(min(onset, 10_000)), rng.random(max(0, 10_000 - onset)) < bad_after]
            for size, onset in onsets.items()}


def bsuite_rows(pd, bad: dict):
    """The rows bsuite's logger writes for these bad-episode sequences: its logged episodes only."""
    episode = np.arange(1, 10_001)
    logged = deep_sea.is_logged(episode)
    return pd.concat([pd.DataFrame({"episode": episode[logged], "total_bad_episodes": np.cumsum(b)[logged],
                                    "size": size}) for size, b in bad.items()], ignore_index=True)


def test_scorer_agrees_with_bsuites_analysis(monkeypatch):
    """bsuite's find_solution and score on the rows its logger would write (logged episodes only). Its analysis
    calls `Series.append`, which pandas 2 removed: the test puts back its meaning (concatenation)."""
    pd = pytest.importorskip("pandas")
    analysis = pytest.importorskip("bsuite.experiments.deep_sea.analysis")
    monkeypatch.setattr(pd.Series, "append", lambda self, other: pd.concat([self, other]), raising=False)

    bad = onset_sequences(np.random.default_rng(0), {10: 0, 12: 60, 14: 900, 16: 4_000, 18: 20_000, 20: 150}, 0.2)
    df = bsuite_rows(pd, bad)

    theirs = analysis.find_solution(df, merge=False).set_index("size")
    ours = {size: deep_sea.solved_episode(b) for size, b in bad.items()}
    for size, solved in ours.items():
        assert bool(theirs.loc[size, "solved"]) == (solved is not None)
        if solved is not None:
            assert int(theirs.loc[size, "episode"]) == solved
    assert deep_sea.score(ours) == pytest.approx(analysis.score(df))
    assert 0 < deep_sea.score(ours) < 1


def test_a_run_stopped_once_every_seed_solved_scores_as_the_whole_budget():
    """A run trains in segments (`budgets`) and stops after the first in which every seed solved: the solved
    episode seen within a segment is the one of the whole budget, for any sequence of bad episodes."""
    assert deep_sea.budgets(10_000) == (1_000, 2_500, 10_000)
    assert deep_sea.budgets(2_000) == (1_000, 2_000) and deep_sea.budgets(500) == (500,)
    rng = np.random.default_rng(1)
    for _ in range(200):
        onset = int(rng.integers(0, 4_000))
        bad = np.r_[np.ones(onset), rng.random(10_000 - onset) < rng.uniform(0.5, 1.0)]
        whole = deep_sea.solved_episode(bad)
        for budget in deep_sea.budgets(10_000):
            early = deep_sea.solved_episode(bad[:budget], budget)
            assert early is None or early == whole


# --- deep_sea_stochastic: the bad episodes are the env's own flag, logged per episode -------------------------------

def test_stochastic_rule_hand_computed():
    rule = deep_sea.STOCHASTIC
    assert deep_sea.PROTOCOLS == {"deep_sea": deep_sea.DETERMINISTIC, "deep_sea_stochastic": rule}
    # no bad episode at all: still not solved before episode 100, the first the stochastic analysis looks at
    assert deep_sea.solved_episode(np.zeros(200), rule=rule) == 100
    assert deep_sea.solved_episode(np.zeros(99), rule=rule) is None
    # 100 bad then good: bad/e < 0.8 from e = 126 on; logged after that: 140 (deep_sea's 90 %: 120)
    bad = np.r_[np.ones(100), np.zeros(900)]
    assert deep_sea.solved_episode(bad, rule=rule) == 140 and deep_sea.solved_episode(bad) == 120
    # 85 % bad throughout: solved under deep_sea's rule, never under the stochastic one
    steady = np.arange(10_000) % 20 < 17
    assert deep_sea.solved_episode(steady) is not None and deep_sea.solved_episode(steady, rule=rule) is None


def test_stochastic_scorer_agrees_with_bsuites_analysis(monkeypatch):
    """bsuite's deep_sea_stochastic find_solution and score (episodes from 100 on, 80 %) on the rows its logger
    would write, as `test_scorer_agrees_with_bsuites_analysis` does for deep_sea."""
    pd = pytest.importorskip("pandas")
    analysis = pytest.importorskip("bsuite.experiments.deep_sea_stochastic.analysis")
    monkeypatch.setattr(pd.Series, "append", lambda self, other: pd.concat([self, other]), raising=False)

    bad = onset_sequences(np.random.default_rng(2), {10: 0, 12: 30, 14: 700, 16: 3_000, 18: 20_000, 20: 90}, 0.25)
    bad[22] = np.arange(10_000) % 20 < 17  # 85 % bad: deep_sea's rule solves it, the stochastic one does not
    df = bsuite_rows(pd, bad)
    theirs = analysis.find_solution(df).drop_duplicates("size").set_index("size")
    ours = {size: deep_sea.solved_episode(b, rule=deep_sea.STOCHASTIC) for size, b in bad.items()}
    for size, solved in ours.items():
        assert bool(theirs.loc[size, "solved"]) == (solved is not None)
        if solved is not None:
            assert int(theirs.loc[size, "episode"]) == solved
    assert ours[10] == 100 and ours[22] is None
    assert deep_sea.score(ours) == pytest.approx(analysis.score(df))
    assert 0 < deep_sea.score(ours) < 1


STOCHASTIC_RUN = ["env=deep_sea_stochastic", "env.size=6", "algo=dqn", "algo.hidden=16", "num_seeds=2",
                  "eval_every=0", "log_every=300", "algo.learning_starts=100", "algo.batch_size=16"]


def test_the_loop_logs_the_flag_once_per_episode(tmp_path):
    """A short train of deep_sea_stochastic writes bsuite's bad-episode flag beside each episode's return (and the
    protocol reads it back per seed); resumed halfway, the same rows; deep_sea's log keeps its four columns."""
    from possjax import compose_config, train
    from possjax.logs import EPISODE_COLUMNS

    cfg = compose_config([*STOCHASTIC_RUN, "total_steps=1200", "checkpoint_every=600"])
    whole = train(jax.random.PRNGKey(0), cfg, tmp_path / "whole", progress=False)
    header = (tmp_path / "whole" / "metrics.csv").read_text().splitlines()[0]
    assert header.split(",") == [*EPISODE_COLUMNS, "bad_episode"]
    flag = whole.episodes["bad_episode"]
    assert len(flag) == 2 * 1200 // 6 and set(np.unique(flag)) == {0, 1}
    read = deep_sea.logged_bad_episodes(tmp_path / "whole", 10_000, 2)
    for seed in range(2):
        np.testing.assert_array_equal(read[seed], flag[whole.episodes["seed"] == seed].astype(bool))
    assert deep_sea.solved_in(tmp_path / "whole", "deep_sea_stochastic", deep_sea.DQN, 200, 2) == [
        deep_sea.solved_episode(b, 200, deep_sea.STOCHASTIC) for b in read]

    half = train(jax.random.PRNGKey(0), compose_config([*STOCHASTIC_RUN, "total_steps=600", "checkpoint_every=600"]),
                 tmp_path / "half", progress=False)
    assert len(half.episodes["bad_episode"]) == 200
    resumed = train(None, compose_config([f"resume={tmp_path / 'half'}", "total_steps=1200"]), tmp_path / "resumed",
                    progress=False)
    assert ((tmp_path / "resumed" / "metrics.csv").read_text() == (tmp_path / "whole" / "metrics.csv").read_text())
    np.testing.assert_array_equal(resumed.episodes["bad_episode"], flag)

    with pytest.raises(ValueError, match="no bad_episode column"):
        (tmp_path / "plain").mkdir()
        (tmp_path / "plain" / "metrics.csv").write_text(",".join(EPISODE_COLUMNS) + "\n6,0,0.0,6\n")
        deep_sea.logged_bad_episodes(tmp_path / "plain", 10, 1)


def test_stochastic_family_reads_scores_and_their_drops():
    """The stochastic report's family: MV-PDQN mev against DQN on its scores, and on each seed's stochastic minus
    deterministic score; the second is not measurable without both agents' deep_sea runs."""
    family = deep_sea.hypotheses_of("deep_sea_stochastic")
    assert family == deep_sea.STOCHASTIC_HYPOTHESES and [h.drop for h in family] == [False, True]
    assert {(h.a, h.b, h.expect) for h in family} == {("MV-PDQN mev", "DQN", "<")}
    assert [h.name for h in deep_sea.hypotheses_of("deep_sea")] == [h[0] for h in deep_sea.HYPOTHESES]
    sizes, seeds = (10, 12), 4
    stochastic = {"MV-PDQN mev": {10: [None, 100, None, None], 12: [None] * 4},
                  "DQN": {10: [100, 100, 100, None], 12: [None, 200, None, None]}}
    deterministic = {"MV-PDQN mev": {10: [1, 1, 1, 1], 12: [1, 1, 1, 1]}, "DQN": {10: [1, 1, 1, 1], 12: [None] * 4}}
    plain, drop = deep_sea.verdicts(stochastic, seeds, sizes, family, deterministic)
    # scores per seed: MV-PDQN 0, .5, 0, 0; DQN .5, 1, .5, 0; drops: MV-PDQN -1, -.5, -1, -1; DQN 0, .5, 0, -.5
    assert plain.n == seeds and plain.diff == pytest.approx(-0.375)
    assert drop.n == seeds and drop.diff == pytest.approx(-0.875) and "minus deep_sea" in drop.reading
    _, missing = deep_sea.verdicts(stochastic, seeds, sizes, family, {"DQN": deterministic["DQN"]})
    assert "MV-PDQN mev (deep_sea)" in missing.reason
