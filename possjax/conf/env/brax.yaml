# Any brax env: env=brax/<name> (e.g. brax/inverted_pendulum) picks this file and sets name to the name given.
name: ???
time_limit: null   # null: 1000 steps, brax's own; N: truncate after N steps; 0: no time limit
backend: mjx       # brax's physics pipeline: mjx, generalized, positional or spring (brax 0.14 starts the last three only on MuJoCo < 4)
