name: stochastic_cartpole
time_limit: null   # null: the env's own limit; N: truncate after N steps; 0: no time limit
