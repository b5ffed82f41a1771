# Zero-step possibilistic model-based learning (thesis Algorithm 3, Section 5.1) on the DDPG actor-critic.
defaults:
  - onestep
  - _self_

name: zerostep
neighbours: 5        # K neighbour states drawn uniformly from the ε-ball around each sampled state
radius: 0.01         # ε (Euclidean); Figure B.6: 0.01 beats 0.05 on Hopper
zerostep_q_at: neighbour  # regress Q(s*, a*) (Section 5.1, default) or Q(s, a) (Algorithm 3 line 36: "real")
