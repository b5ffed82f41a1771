# Zero-step possibilistic model-based learning (thesis Algorithm 3, Section 5.1) on the DDPG actor-critic.
defaults:
  - onestep
  - _self_

name: zerostep
neighbours: 5        # K neighbour states drawn uniformly from the ε-ball around each sampled state
radius: 0.01         # ε; Figure B.6: 0.01 beats 0.05 on Hopper
neighbourhood: ball  # where the K neighbours are drawn: ball, the Euclidean ε-ball; cube, s + [-ε, ε]^d (the thesis code)
neighbour_actor: online  # a*_k from the online actor μ_φ (Algorithm 3 line 27) or the target actor μ⁻ (target, the thesis code)
zerostep_q_at: neighbour  # regress Q(s*, a*) (Section 5.1, default) or Q(s, a) (Algorithm 3 line 36: "real")
neighbour_max: false  # with zerostep_q_at=real: true, one target per (s, a), the max over neighbours too (the thesis code); false, the mean over neighbours of the squared errors
