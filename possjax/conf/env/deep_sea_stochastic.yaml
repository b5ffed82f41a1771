# bsuite's DeepSea with its stochastic transitions and rewards (envs/deep_sea.py): an N x N grid, one rewarding path of N right moves.
name: deep_sea_stochastic
size: 10           # N: bsuite's deep-exploration sweep runs 10, 12, ..., 50
mapping_seed: 42   # bsuite's action mapping, np.random.RandomState(mapping_seed).binomial(1, 0.5, [N, N]); 42 at every size in bsuite's sweep
time_limit: null   # null: N steps, the episode's own length
