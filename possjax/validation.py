"""The values every config key may take, in one table, checked before anything runs.

Every key of `experiments/conf/config.yaml` and of every `experiments/conf/algo/*.yaml`
has a rule here (tests/test_validation.py walks them all), so a new key without a
rule fails the tests instead of accepting anything. Choices between code paths
(`algo.loss`, `algo.action_selection`, ...) differ per algo and are checked by the
algo's own `check`; here they only have to be strings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf

from possjax.agents.base import ConfigError

_MISSING = object()


@dataclass(frozen=True)
class Integer:
    low: int | None = None  # inclusive
    nullable: bool = False
    below: int | None = None  # exclusive upper bound, shown as a power of two

    def describe(self) -> str:
        if self.below is not None:
            return f"an integer in [{self.low}, 2**{self.below.bit_length() - 1})"
        return {None: "an integer", 0: "a non-negative integer", 1: "a positive integer"}.get(
            self.low, f"an integer >= {self.low}") + (" or null" if self.nullable else "")

    def problem(self, value) -> str | None:
        if value is None and self.nullable:
            return None
        if (not isinstance(value, int) or isinstance(value, bool) or (self.low is not None and value < self.low)
                or (self.below is not None and value >= self.below)):
            return self.describe()
        return None


@dataclass(frozen=True)
class Real:
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # True: value > low (not >=)
    high_open: bool = False  # True: value < high (not <=)
    nullable: bool = False  # None allowed (e.g. "null: use lr")

    def describe(self) -> str:
        lo = "" if self.low is None else ("(" if self.low_open else "[") + f"{self.low:g}"
        hi = "" if self.high is None else f"{self.high:g}" + (")" if self.high_open else "]")
        if self.low is not None and self.high is not None:
            text = f"a number in {lo}, {hi}"
        elif self.low is not None:
            text = f"a number {'>' if self.low_open else '>='} {self.low:g}"
        elif self.high is not None:
            text = f"a number {'<' if self.high_open else '<='} {self.high:g}"
        else:
            text = "a finite number"
        return text + (" or null" if self.nullable else "")

    def problem(self, value) -> str | None:
        if value is None:
            return None if self.nullable else self.describe()
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            return self.describe()
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return self.describe()
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return self.describe()
        return None


@dataclass(frozen=True)
class Text:
    nullable: bool = False

    def problem(self, value) -> str | None:
        if value is None and self.nullable:
            return None
        return None if isinstance(value, str) else "a string" + (" or null" if self.nullable else "")


@dataclass(frozen=True)
class Flag:
    def problem(self, value) -> str | None:
        return None if isinstance(value, bool) else "true or false"


POSITIVE = Integer(1)
COUNT = Integer(0)
RATE = Real(0.0, low_open=True)  # learning rates and widths: > 0
OPTIONAL_RATE = Real(0.0, low_open=True, nullable=True)
FRACTION = Real(0.0, 1.0)  # probabilities and discounts: [0, 1]

RULES = {
    # run settings (config.yaml)
    "seed": Integer(0, below=2**64),  # all 64 bits make the key (possjax.train.seed_key): no two seeds share one
    "num_seeds": POSITIVE,
    "total_steps": POSITIVE,  # with total_episodes: unused
    "total_episodes": Integer(1, nullable=True),  # null: the run is budgeted in total_steps
    "log_every": POSITIVE,
    "eval_every": COUNT,  # 0: never evaluate
    "eval_episodes": POSITIVE,
    "checkpoint_every": COUNT,  # 0: only at the end
    "keep_checkpoints": POSITIVE,
    "resume": Text(nullable=True),
    "compile_cache": Text(nullable=True),
    # (`sweep`, empty unless set, is checked by possjax.sweep: each variant's values by these rules)
    "env.name": Text(),
    "env.time_limit": Integer(0, nullable=True),  # null: the env's own limit; 0: none
    "env.terminal_reward": Text(),  # sparse_lunar_lander; its choices are checked by the env
    "protocol.name": Text(),  # paper or thesis_code, checked by possjax.config.check_config
    "algo.name": Text(),
    # where the metrics also go (experiments/conf/logger/; the choices are checked by possjax.loggers.check)
    "logger.name": Text(),
    "logger.project": Text(),
    "logger.entity": Text(nullable=True),
    "logger.group": Text(nullable=True),
    "logger.mode": Text(nullable=True),
    # networks and optimisation (every algo)
    "algo.hidden": POSITIVE,
    "algo.layers": COUNT,  # 0: a linear map
    "algo.lr": RATE,
    "algo.actor_lr": OPTIONAL_RATE,
    "algo.critic_lr": OPTIONAL_RATE,
    "algo.model_lr": OPTIONAL_RATE,
    "algo.reward_lr": OPTIONAL_RATE,
    "algo.max_grad_norm": OPTIONAL_RATE,
    "algo.model_layers": Integer(0, nullable=True),  # null: layers
    "algo.model_activation": Text(nullable=True),  # null: activation
    "algo.batch_size": POSITIVE,
    "algo.buffer_size": POSITIVE,
    "algo.train_every": POSITIVE,
    "algo.learning_starts": COUNT,
    "algo.gamma": FRACTION,
    "algo.epsilon": FRACTION,
    "algo.tau": Real(0.0, 1.0, low_open=True),  # 0 would freeze the target network
    # possibilistic parts
    "algo.beta": Real(),  # log-variance weight: negative values (pessimism) are meaningful
    "algo.var_floor": RATE,
    "algo.size": POSITIVE,
    "algo.alpha": Real(0.0, 1.0, high_open=True),  # EMA floor: 1 would freeze the weights
    "algo.atoms": Integer(2),
    "algo.v_min": Real(),
    "algo.v_max": Real(),
    "algo.sigma": RATE,
    "algo.count_bits": Integer(1),  # the pseudo-count table has 2^count_bits rows per action
    "algo.resample_below": Real(0.0, 1.0, low_open=True, nullable=True),  # θ on the possibility; null: off
    "algo.resample_patience": POSITIVE,
    "algo.resample_noise": Real(0.0),  # 0: an exact copy of the best member
    "algo.ema_prior": Flag(),
    "algo.weight_floor": Real(0.0, 1.0, high_open=True),  # 0: no floor; 1 would pin every weight at 1
    "algo.kappa": Real(),  # weight of the members' disagreement: negative values (pessimism) are meaningful
    # model-based parts
    "algo.noise": Real(0.0),
    "algo.target_actor": Flag(),
    "algo.samples": POSITIVE,
    "algo.plan_every": POSITIVE,
    "algo.neighbours": POSITIVE,
    "algo.radius": Real(0.0),
    "algo.quantile_tau": Real(0.0, 0.5, low_open=True, high_open=True),  # the lower of the two quantile levels
    "algo.predict_delta": Flag(),
    "algo.imagined_termination": Flag(),
    "algo.min_log_std": Real(),
    "algo.max_log_std": Real(),
    "algo.plan_probability": Real(0.0, 1.0, nullable=True),  # null: plan every plan_every env steps
    "algo.neighbour_max": Flag(),
    # choices of code path, checked by each algo's `check`
    "algo.loss": Text(),
    "algo.action_selection": Text(),
    "algo.target": Text(),
    "algo.possibility_update": Text(),
    "algo.state_model": Text(),
    "algo.aggregate": Text(),
    "algo.zerostep_q_at": Text(),
    "algo.variance_scaling": Text(),
    "algo.sigma_scaling": Text(),
    "algo.activation": Text(),
    "algo.conservative_target": Text(),
    "algo.weight_normalisation": Text(),
    "algo.actor_output": Text(),
    "algo.target_update": Text(),
    "algo.reward_inputs": Text(),
    "algo.sample_aggregate": Text(),
    "algo.neighbourhood": Text(),
    "algo.neighbour_actor": Text(),
}

# Pairs that must be ordered: (smaller, larger, strict, why).
ORDERED = [
    ("algo.batch_size", "algo.buffer_size", False, "a batch is drawn from the buffer, so it cannot be larger"),
    ("algo.v_min", "algo.v_max", True, "the atoms span [v_min, v_max]"),
    ("algo.min_log_std", "algo.max_log_std", True, "they clip the Gaussian state model's log σ"),
    ("algo.learning_starts", "total_steps", True, "no update would ever happen"),
]


def check_values(cfg: DictConfig) -> None:
    """Raise ConfigError naming the first key whose value is outside its meaningful range."""
    for key, rule in RULES.items():
        if OmegaConf.select(cfg, key, default=_MISSING) is _MISSING:
            continue  # keys of other algos
        value = OmegaConf.select(cfg, key)
        need = rule.problem(value)
        if need is not None:
            raise ConfigError(f"{key} must be {need}, got {value!r}.")
    for small, large, strict, why in ORDERED:
        a, b = OmegaConf.select(cfg, small, default=None), OmegaConf.select(cfg, large, default=None)
        if a is not None and b is not None and (a >= b if strict else a > b):
            relation = "must be below" if strict else "is larger than"
            raise ConfigError(f"{small} ({a}) {relation} {large} ({b}): {why}.")
