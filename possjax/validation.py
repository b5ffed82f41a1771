"""The values every config key may take, checked before anything runs.

Every key of `experiments/conf/config.yaml` (and of the env and logger files) has a rule
in `RULES` here (tests/test_validation.py walks them all), so a new key without a rule
fails the tests instead of accepting anything. The `algo.*` keys take theirs from the
algo's config dataclass (`possjax.agents.hyper`), where each field has its rule, choices
between code paths (`algo.loss`, `algo.action_selection`, ...) included (`Choice`).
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
class Choice:
    """One of a few strings (or values) that pick a code path."""

    values: tuple
    why: str = ""  # shown after the choices, e.g. why an option other algos have is not one
    nullable: bool = False  # None allowed (e.g. "null: the shared activation")

    def problem(self, value) -> str | None:
        if (value is None and self.nullable) or (isinstance(value, str) and value in self.values):
            return None
        return (f"one of {', '.join(map(str, self.values))}" + (" or null" if self.nullable else "")
                + (f" ({self.why})" if self.why else ""))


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
    "eval_video": Flag(),  # a GIF of seed 0's first evaluation episode at each evaluation (possjax.videos)
    "checkpoint_every": COUNT,  # 0: only at the end
    "keep_checkpoints": POSITIVE,
    "resume": Text(nullable=True),
    "compile_cache": Text(nullable=True),
    # (`sweep`, empty unless set, is checked by possjax.sweep: each variant's values by these rules)
    "env.name": Text(),
    "env.time_limit": Integer(0, nullable=True),  # null: the env's own limit; 0: none
    "env.terminal_reward": Text(),  # sparse_lunar_lander; its choices are checked by the env
    "env.backend": Choice(("mjx", "generalized", "positional", "spring"), "brax's physics pipelines"),  # brax/<name>
    "env.size": Integer(2),  # deep_sea: the grid's side N
    "env.mapping_seed": Integer(0, below=2**32),  # deep_sea: NumPy's RandomState seed of bsuite's action mapping
    "protocol.name": Text(),  # paper or thesis_code, checked by possjax.config.check_config
    "algo.name": Text(),  # registered or not: checked by possjax.agents.get
    # the algo's own keys: the rules of its config dataclass (`algo_rules`)
    # where the metrics also go (experiments/conf/logger/; the choices are checked by possjax.loggers.check)
    "logger.name": Text(),
    "logger.project": Text(),
    "logger.entity": Text(nullable=True),
    "logger.group": Text(nullable=True),
    "logger.mode": Text(nullable=True),
}

# Pairs that must be ordered: (smaller, larger, strict, why).
ORDERED = [
    ("algo.batch_size", "algo.buffer_size", False, "a batch is drawn from the buffer, so it cannot be larger"),
    ("algo.v_min", "algo.v_max", True, "the atoms span [v_min, v_max]"),
    ("algo.min_log_std", "algo.max_log_std", True, "they clip the Gaussian state model's log σ"),
    ("algo.learning_starts", "total_steps", True, "no update would ever happen"),
]


def algo_rules(name: str) -> dict:
    """{"algo.KEY": rule} of algo `name`, from its config dataclass; {} for an unregistered name (which
    `possjax.config.check_config` refuses)."""
    from possjax import agents
    from possjax.agents import hyper

    if name not in agents.names():
        return {}
    return {f"algo.{key}": rule for key, rule in hyper.rules(agents.config_class(name)).items()}


def check_values(cfg: DictConfig) -> None:
    """Raise ConfigError naming the first key whose value is outside its meaningful range."""
    name = OmegaConf.select(cfg, "algo.name", default=None)
    for key, rule in {**RULES, **algo_rules(str(name))}.items():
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
