# Any gymnax env: env=gymnax/<id> (e.g. gymnax/Acrobot-v1) picks this file and sets name to the id given.
name: ???
time_limit: null   # null: gymnax's own limit (its params' max_steps_in_episode); N: truncate after N steps; 0: no time limit
