"""Which algo runs on which env: the pairs a refused pairing (`PairingError`) is told about.

An algo's `check(spec, cfg)` is the one judge of whether it runs on an env (its action
space, its observations). `pairs_that_work` asks it, with the algo's default settings,
about every registered env and every algo, so what a refusal lists is what the checks
accept, not a table kept beside them. Names without registration stand in by an
example of each kind of action space (`EXAMPLES`); brax's envs all have continuous
actions in a box, so an algo that runs on gymnax's Box actions runs on them too (none
is built here: building one takes seconds).
"""

from __future__ import annotations

from possjax import agents
from possjax import envs
from possjax.types import PairingError

# Envs named without registration, one per kind of action space, and what each stands for.
EXAMPLES = {
    "gymnax/Acrobot-v1": "any gymnax/<id> with discrete actions",
    "gymnax/Pendulum-v1": "any gymnax/<id> with Box actions and any brax/<name>",
}


def runs(algo: str, spec: envs.EnvSpec) -> bool:
    """Whether algo `algo`, at its default settings, runs on an env of `spec`."""
    module = agents.get(algo)
    try:
        if hasattr(module, "check"):
            module.check(spec, agents.complete({"name": algo}))
    except PairingError:
        return False
    return True


def pairs_that_work(algo: str, spec: envs.EnvSpec) -> str:
    """The algos that run on the env of `spec`, and the envs `algo` runs on, as sentences for a refusal."""
    algos = [a for a in agents.names() if runs(a, spec)]
    here = f"On env={spec.name} these algos run: {', '.join(algos)}." if algos else f"No algo runs on env={spec.name}."
    specs = {name: env.spec for name, env in envs.built([*envs.names(), *EXAMPLES]).items()}
    where = [name for name, s in specs.items() if runs(algo, s)]
    if not where:
        return f"{here} algo={algo} runs on none of the registered envs."
    kinds = [EXAMPLES[name] for name in where if name in EXAMPLES]
    return f"{here} algo={algo} runs on env={', '.join(where)}" + (f", so on {' and '.join(kinds)}" if kinds else "") + "."
