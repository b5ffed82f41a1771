# Mean–Variance Possibilistic DQN (thesis Section 3.2, Algorithm 1); shares DQN's loop settings.
defaults:
  - dqn
  - _self_
name: pdqn
loss: kl                 # kl (the thesis's choice) or w2; the thesis code's "Dkl" is mse_var, (μ - μ_tgt)² + σ², and its "Wasserstein" is nll, the Gaussian NLL ½ log 2πσ² + (μ_tgt - μ)²/2σ² (both ignore σ²_tgt)
action_selection: mev    # mev: q* = (μ + √(μ² + 4σ²))/2 (thesis); mev_sup: q*·f(q*), the supremum itself; mev_sup_relative: b + sup_q (q-b) f(q), b = min_a μ(s,a) (shift-invariant); logvar: μ + β log σ²; std: μ + β σ (defined in the thesis code, unused by it); greedy: μ
beta: 0.25               # weight of log σ² (logvar) or σ (std) (thesis: 0.25, 0.5; its code also ran -0.25 and 0)
var_floor: 1.0e-2        # floor of the target variance (it is 0 at terminal transitions)
variance_scaling: none   # none; count: target variance × 1/(1 + N̂(s,a)), N̂ a hashed pseudo-count (possjax/counts.py)
count_bits: 12           # variance_scaling=count: SimHash bits, a table of 2^bits × actions counts
