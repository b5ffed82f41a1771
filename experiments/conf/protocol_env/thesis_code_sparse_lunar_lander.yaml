# protocol=thesis_code: src/custom_env.py's SparseLunarLander, built without gym.make (no 1000-step TimeLimit),
# pays +1 on termination if the lander is still awake (crash, off screen) and -1 if it came to rest.
time_limit: 0
terminal_reward: awake
