"""The typed configs of zerostep and onestep (`possjax.agents.model_based`, thesis Algorithms 3 and 4).

They live here, not in model_based.py, only until that module's restructuring is merged: then they move into it
(and its `.get` fallbacks and choice checks, which these rules make redundant, go). See `possjax.agents.hyper`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from possjax.agents.ddpg import DDPGConfig
from possjax.agents.hyper import hyper
from possjax.validation import OPTIONAL_RATE, POSITIVE, Choice, Flag, Integer, Real

STATE_MODELS = ("gaussian", "quantile")  # = model_based.STATE_MODELS


@dataclass(frozen=True)
class OneStepConfig(DDPGConfig):
    """One-step possibilistic model-based learning (thesis Algorithm 4, Section 5.2) on the DDPG actor-critic."""

    name: ClassVar[str] = "onestep"
    state_model: str = hyper("gaussian", Choice(STATE_MODELS),
                             doc="gaussian: mean-variance network, NLL (5.3.2); quantile: τ and 1-τ networks, "
                                 "pinball (5.3.1)")
    quantile_tau: float = hyper(0.1, Real(0.0, 0.5, low_open=True, high_open=True), traced=True,
                                doc="quantile bounds τ and 1-τ (thesis: 0.1 and 0.9)")
    samples: int = hyper(5, POSITIVE, doc="n imagined successors per transition; the target is the max over them")
    plan_every: int = hyper(50, POSITIVE, doc="env steps between planning updates (a multiple of train_every)")
    model_lr: float | None = hyper(None, OPTIONAL_RATE, traced=True, doc="state-model Adam rate (null: lr)")
    reward_lr: float | None = hyper(None, OPTIONAL_RATE, traced=True, doc="reward-model Adam rate (null: lr)")
    predict_delta: bool = hyper(True, Flag(), doc="the state model predicts s' - s (true) or s' itself (false)")
    model_layers: int | None = hyper(None, Integer(0, nullable=True),
                                     doc="hidden layers of the state model (null: layers)")
    model_activation: str | None = hyper(None, Choice(("relu", "sigmoid"), nullable=True),
                                         doc="hidden activation of the state model, relu or sigmoid (null: "
                                             "activation)")
    reward_inputs: str = hyper("sas", Choice(("sas", "ss")),
                               doc="the reward model's inputs: sas, g(s, a, s') (Algorithms 3-4); ss, R(s, s') (the "
                                   "thesis code)")
    sample_aggregate: str = hyper("max", Choice(("max", "min")),
                                  doc="the imagined targets' aggregate: max (optimistic, the thesis) or min (the "
                                      "code's pessimistic use_min)")
    plan_probability: float | None = hyper(None, Real(0.0, 1.0, nullable=True), traced=True,
                                           doc="null: a planning update every plan_every env steps; p: each update "
                                               "uses the imagined targets instead of the real ones with probability "
                                               "p (the code's rl_p; plan_every unused)")
    min_log_std: float = hyper(-10.0, Real(), traced=True, doc="clip of the Gaussian state model's log σ")
    max_log_std: float = hyper(2.0, Real(), traced=True)
    imagined_termination: bool = hyper(False, Flag(),
                                       doc="true: an imagined successor the env calls terminal (its predicate on "
                                           "observations, MuJoCo envs) is not bootstrapped")


@dataclass(frozen=True)
class ZeroStepConfig(OneStepConfig):
    """Zero-step possibilistic model-based learning (thesis Algorithm 3, Section 5.1) on the DDPG actor-critic."""

    name: ClassVar[str] = "zerostep"
    neighbours: int = hyper(5, POSITIVE, doc="K neighbour states drawn uniformly from the ε-ball around each "
                                             "sampled state")
    radius: float = hyper(0.01, Real(0.0), traced=True, doc="ε; Figure B.6: 0.01 beats 0.05 on Hopper")
    neighbourhood: str = hyper("ball", Choice(("ball", "cube")),
                               doc="where the K neighbours are drawn: ball, the Euclidean ε-ball; cube, s + [-ε, ε]^d "
                                   "(the thesis code)")
    neighbour_actor: str = hyper("online", Choice(("online", "target")),
                                 doc="a*_k from the online actor μ_φ (Algorithm 3 line 27) or the target actor μ⁻ "
                                     "(target, the thesis code)")
    zerostep_q_at: str = hyper("neighbour", Choice(("neighbour", "real")),
                               doc="regress Q(s*, a*) (Section 5.1, default) or Q(s, a) (Algorithm 3 line 36: "
                                   "\"real\")")
    neighbour_max: bool = hyper(False, Flag(),
                                doc="with zerostep_q_at=real: true, one target per (s, a), the max over neighbours "
                                    "too (the thesis code); false, the mean over neighbours of the squared errors")


CONFIGS = {"onestep": OneStepConfig, "zerostep": ZeroStepConfig}
