# protocol=thesis_code: src/custom_env.py builds StochasticCartPole without gym.make, so without the 500-step TimeLimit.
time_limit: 0
