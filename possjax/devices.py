"""How possjax runs on CPU hosts: one XLA device per seed, and straight-line RNG.

On CPU, XLA runs one program on one core and handles vmapped (batched) small
matmuls poorly: measured here, 3 vmapped DQN seeds on one CPU device ran slower
in total than a single seed. Splitting the host into one XLA CPU device per seed
and sharding the seed axis across them (vmap still runs inside each device) ran
2.5-3x faster. On an accelerator the seeds simply share its device(s).

One seed per device is also what makes a run's numbers independent of the
process: several seeds batched on one CPU device compile to another program
(other fusions, another summation order in the gradients), which changed the
output layer's gradient in the 9th digit at the first update and seed 1's
episodes after ~17k steps. So on CPU a run always gets exactly one device per
seed, the same program from the CLI and from Python: `train` asks for exactly
`num_seeds` devices if JAX has not started yet (JAX creates them at its first
computation), `import possjax` asks for `DEFAULT_CPU_DEVICES` in case the user
starts JAX before calling `train`, and a run with more seeds than the process
has CPU devices is refused with a message that says how to get them.

Everything `import possjax` does to the process, all of it from here:
- before JAX starts: `jax_num_cpu_devices` = DEFAULT_CPU_DEVICES, and `CPU_XLA_FLAGS` added to `XLA_FLAGS`
  (a flag already there wins);
- on CPU, JAX's lowering of threefry (`unroll_threefry_on_cpu`) and of small Cholesky factorisations and
  triangular solves (`possjax.cpu_linalg.install`) is replaced for every program of the process, with the same
  results; these use JAX's private `jax._src` modules (`PRIVATE_APIS`), which is why jax is pinned to one
  minor version, and tests/test_devices.py fails, naming the API, if a JAX release moves one;
- `possjax.envs` and `possjax.experiments` name the top-level `envs/` and `experiments/` folders
  (possjax/__init__.py), so that one installed package holds them.
"""

from __future__ import annotations

import os

import jax
from jax.sharding import Mesh

from possjax import cpu_linalg
from possjax.types import ConfigError


# Asked for at `import possjax`: the default num_seeds, so a user's `train(jax.random.PRNGKey(0), cfg)`, whose
# key starts JAX before `train` can ask, gets its one device per seed. Not more: idle extra CPU devices slowed
# 3-seed DQN by 10% (4 devices) to 27% (8 devices) on a 2-core machine.
DEFAULT_CPU_DEVICES = 3


# The private APIs possjax uses, as (module, names): if one is gone, its hook silently does nothing at run time
# (slower programs, same numbers), so `missing_private_apis` is checked by the test suite instead.
PRIVATE_APIS = (
    ("jax._src.xla_bridge", ("backends_are_initialized",)),  # jax_started
    ("jax._src.interpreters.mlir", ("register_lowering", "lower_fun")),  # the CPU lowerings below
    ("jax._src.random.threefry2x32", ("threefry2x32_p", "_threefry2x32_lowering_rule")),  # unroll_threefry_on_cpu
    ("jax._src.lax.linalg", ("cholesky_p", "triangular_solve_p", "_cholesky_cpu_lowering",
                             "_triangular_solve_cpu_lower")),  # possjax.cpu_linalg
    ("mujoco.mjx._src.forward", ("forward", "_integrate_pos", "_advance")),  # envs/mujoco.py rk4_step
    ("mujoco.mjx._src.scan", ("flat",)),
)


def missing_private_apis() -> list[str]:
    """The entries of PRIVATE_APIS this installation lacks, one message each."""
    import importlib

    problems = []
    for module, names in PRIVATE_APIS:
        try:
            found = importlib.import_module(module)
        except ImportError as error:
            problems.append(f"{module} cannot be imported ({error})")
            continue
        problems += [f"{module}.{name} is missing" for name in names if not hasattr(found, name)]
    return problems


def jax_started() -> bool:
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()


# XLA CPU flags set before JAX starts (a flag the user already put in XLA_FLAGS wins).
# - Fusion emitters off: XLA's newer "fusion emitters" compile our many small fusions slower and no faster
#   (MJX Hopper's physics compiled in 11 s instead of 16 s and ran 10-18% faster, CartPole DQN compiled in 8 s
#   instead of 10.5 s and LunarLander MV-PDQN in 21 s instead of 32 s, at the same env-steps/s).
# - Small while loops as one kernel: XLA CPU runs a program as a sequence of "thunks" (one per fusion, dot,
#   loop iteration...). MJX's physics is ~8,000 tiny thunks per Hopper env step, and dispatching them was
#   where its time went. A while loop whose one iteration touches fewer bytes than the threshold, and holds no
#   scatter, sort, custom call or library fusion, is compiled into one kernel instead. 1 MB takes the env
#   loops (one Hopper env step touches ~120 KB, Walker2d ~210 KB, plus the acting network) and leaves the
#   networks' updates (2-60 MB per update: dqn, ddpg, ensemble, planning) to the thunks, whose matmuls are
#   faster. `possjax.cpu_linalg` takes the LAPACK custom calls out of MJX, and MuJoCo envs compile without
#   YNNPACK dot fusions (`MujocoEnv.xla_options`), so a whole MJX env step is one kernel: one Hopper env on
#   one device went from 568 to 4,400 env-steps/s, and 3-seed CartPole DQN from 60,000 to 72,000.
CPU_XLA_FLAGS = {
    "--xla_cpu_use_fusion_emitters": "false",
    "--xla_backend_extra_options": "xla_cpu_small_while_loop_byte_threshold=1000000",
}


def prepare_cpu(num_seeds: int, strict: bool = True) -> None:
    """Ask for exactly one CPU device per seed and set `CPU_XLA_FLAGS` if JAX has not started yet; unroll threefry
    and small Cholesky factorisations (`possjax.cpu_linalg`).

    Once JAX has started, its device count is fixed: with `strict`, asking for more CPU devices than it has
    raises RuntimeError (a new process is the only way to get them); `import possjax` and `train` ask
    without `strict` and leave the refusal to `check_devices`.
    """
    if not jax_started():
        jax.config.update("jax_num_cpu_devices", int(num_seeds))
        _add_xla_flags(CPU_XLA_FLAGS)
    elif strict and jax.default_backend() == "cpu" and len(jax.devices()) < num_seeds:
        raise RuntimeError(_too_late(num_seeds, len(jax.devices())) + ".")
    unroll_threefry_on_cpu()
    cpu_linalg.install()


def _too_late(wanted: int, have: int) -> str:
    """The fix, for a process where JAX has started: JAX fixes its CPU device count at its first computation
    (making a key included), so only a new process that asks before that can have more."""
    return (f"JAX started with {have} CPU device{'s' if have > 1 else ''}, and a running JAX cannot add devices: "
            f"start a new process and call possjax.devices.prepare_cpu({wanted}) before its first JAX computation "
            f"(right after import possjax, which asks for {DEFAULT_CPU_DEVICES}; making a key is a JAX computation)")


def _add_xla_flags(flags: dict[str, str]) -> None:
    present = os.environ.get("XLA_FLAGS", "")
    names = {item.split("=", 1)[0] for item in present.split()}
    extra = [f"{name}={value}" for name, value in flags.items() if name not in names]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([present, *extra]).strip()


def check_devices(num_seeds: int, what: str | None = None) -> None:
    """Refuse a CPU run whose seeds (a sweep's lanes: `what` says so) cannot each have their own device
    (their numbers would change)."""
    have = len(jax.devices())
    if jax.default_backend() == "cpu" and have < num_seeds:
        raise ConfigError(f"{what or f'num_seeds={num_seeds}'} needs one CPU device per seed, but "
                          + _too_late(num_seeds, have) + "; a run of fewer seeds there leaves devices idle, with the "
                          "same numbers. Or make this run the new process's first JAX work, with key=None (the "
                          "config's seed): train then asks for the devices itself.")


def unroll_threefry_on_cpu() -> None:
    """Lower JAX's threefry hash on CPU as straight-line code, as on every other platform.

    On CPU JAX emits each threefry call as a 5-trip while loop (smaller HLO). Our
    loops draw a few tiny random numbers every env step, and each draw then costs
    ~80 loop thunks: measured, 3-seed DQN on CartPole spent about a quarter of
    its time there. The unrolled form computes the same bits; with it that run
    went from ~500 to ~390 CPU-µs per iteration. If JAX's internals move, this does nothing.
    """
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        mlir.register_lowering(threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):
        pass


def seed_mesh(num_seeds: int) -> Mesh:
    """A 1-D mesh named "seed": on CPU one device per seed, elsewhere the largest device count dividing `num_seeds`."""
    devices = jax.devices()
    if jax.default_backend() == "cpu":
        check_devices(num_seeds)
        return Mesh(devices[:num_seeds], ("seed",))
    count = max(d for d in range(1, min(len(devices), num_seeds) + 1) if num_seeds % d == 0)
    return Mesh(devices[:count], ("seed",))
