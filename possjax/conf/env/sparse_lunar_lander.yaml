name: sparse_lunar_lander
time_limit: null   # null: the env's own limit; N: truncate after N steps; 0: no time limit
terminal_reward: rest  # the ±1 on termination: rest, +1 if the lander came to rest (prose); awake, +1 if still awake (crash, off screen), as the thesis code computes
