"""Facts of the thesis's experiments (§6.3, Chapter 7, Appendix B) that the reproduction, its claims and its
report share."""

DISCRETE = ("cartpole", "stochastic_cartpole", "lunar_lander", "sparse_lunar_lander")  # Figures 7.1 and 7.2
CONTINUOUS = ("hopper", "sparse_hopper", "walker2d", "sparse_walker2d")  # Figure 7.3

# §6.3: "We train each agent for 5000 episodes, with results averaged over 3 random seeds. CartPole-v1 is only
# tested for 1000" (StochasticCartPole too gets 5,000: §7.2 speaks of its curves "even after 5000 episodes").
EPISODES = {"cartpole": 1000}
DEFAULT_EPISODES = 5000
TWO_STATE_EPISODES = 1000  # Figure B.5 states no budget: 1,000 ten-step episodes (10,000 updates)
SEEDS = 3

CARTPOLE_SOLVED = 475.0  # Gymnasium's reward_threshold of CartPole-v1 (its maximum return is 500)


def episodes(env: str) -> int:
    """The thesis's episode budget per seed in `env`."""
    return TWO_STATE_EPISODES if env == "two_state" else EPISODES.get(env, DEFAULT_EPISODES)
