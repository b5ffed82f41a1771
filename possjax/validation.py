"""The values every key of a run config may take, checked before anything runs.

Every key of `possjax/conf/run.yaml` (and of the env and logger files) has a rule
in `RULES` here (tests/test_validation.py walks them all), so a new key without a rule
fails the tests instead of accepting anything. The `algo.*` keys take theirs from the
algo's config dataclass (`possjax.hyper`), where each field has its rule, choices
between code paths (`algo.loss`, `algo.action_selection`, ...) included (`Choice`).
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from possjax import agents, conf, hyper
from possjax.rules import COUNT, POSITIVE, Choice, Flag, Integer, Text
from possjax.types import ConfigError

_MISSING = object()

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
    "algo.name": Text(),  # registered or not: checked by possjax.agents.get
    # the algo's own keys: the rules of its config dataclass (`algo_rules`)
    # where the metrics also go (possjax/conf/logger/; the choices are checked by possjax.loggers.check)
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
    if name not in agents.names():
        return {}
    return {f"algo.{key}": rule for key, rule in hyper.rules(agents.config_class(name)).items()}


def check_values(cfg: DictConfig) -> None:
    """Raise ConfigError naming the first key whose value is outside its meaningful range."""
    name = OmegaConf.select(cfg, "algo.name", default=None)
    for key, rule in {**RULES, **conf.app_rules(), **algo_rules(str(name))}.items():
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
