name: walker2d
time_limit: null   # null: the env's own limit; N: truncate after N steps; 0: no time limit
