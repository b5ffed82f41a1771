# Possibilistic ensemble of mean–variance networks (thesis Ch. 8 future work; possjax/agents/mv_ensemble.py).
# Ensemble keys (size, possibility_update, alpha, max_grad_norm) come from ensemble.yaml, the network from dqn.yaml.
defaults:
  - ensemble
  - _self_
name: mv_ensemble
target: independent           # independent: each member its own MV-PDQN target; conservative: μ_tgt = r + γ min_j μ_j⁻(s', a'), a' = argmax min_j μ_j⁻
loss: kl                      # MV-PDQN loss of each member: kl (thesis) or w2
var_floor: 1.0e-2             # floor of the target variance (it is 0 at terminal transitions)
action_selection: disagreement  # disagreement: argmax_a m + κ d (p-weighted mean and spread of the members' μ); mean: argmax_a m
kappa: 1.0                    # weight κ of the members' disagreement d (epistemic) in the action rule
variance_scaling: none        # none; count: target variance × 1/(1 + N̂(s,a)), N̂ a hashed pseudo-count (possjax/counts.py)
count_bits: 12                # variance_scaling=count: SimHash bits, a table of 2^bits × actions counts
