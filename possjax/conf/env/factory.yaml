# An env made by a function of one's own: env=package.module:function (it returns a possjax.envs.Environment), or a
# name given to possjax.envs.register in code. Either picks this file and sets name; further keys (+env.KEY=VALUE)
# are the function's keyword arguments.
name: ???
time_limit: null   # null: the env's own limit; N: truncate after N steps; 0: no time limit
