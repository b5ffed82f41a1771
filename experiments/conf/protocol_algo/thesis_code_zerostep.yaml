# protocol=thesis_code, algo=zerostep: the code's ActorCriticLossMaxMaxFix_zerostep (src/loss_func.py) in its loop.
defaults:
  - thesis_code_onestep
  - _self_
zerostep_q_at: real     # regresses Q(s, a) of the real pair (Algorithm 3 line 36) ...
neighbour_max: true     # ... on the max over neighbours and successors (torch.max over both)
neighbourhood: cube     # s + (2 U(0,1) - 1) ε per component
neighbour_actor: target # a* = target_actor(s*)
