"""Hopper and Walker2d on MuJoCo MJX with Gymnasium's v5 semantics, and their sparse variants.

Models: `envs/assets/hopper.xml` and `envs/assets/walker2d.xml` are verbatim copies of
the MJCF files Gymnasium 1.x ships for Hopper-v5 (`hopper.xml`) and Walker2d-v5
(`walker2d_v5.xml`, feet friction 1.9). RK4 integrator, timestep 0.002 s.

One env step (identical to Gymnasium v5 with its default arguments):

- the action is written to `ctrl` (MuJoCo clamps it to the actuators' ctrlrange
  [-1, 1]) and the physics is stepped `FRAME_SKIP = 4` times, so `dt = 0.008` s;
- observation = concat(qpos[1:], clip(qvel, -10, 10)) (v5's default
  `exclude_current_positions_from_observation=True`): 11 floats for Hopper, 17 for
  Walker2d;
- reward = forward_reward_weight * x_velocity + healthy_reward * is_healthy
  - ctrl_cost_weight * sum(action²), with x_velocity = (x_after - x_before) / dt of
  the root x slide joint (qpos[0]), is_healthy evaluated on the state after the step
  (v5 pays no healthy reward on the step that terminates), weights 1.0 / 1.0 / 1e-3;
- terminated = not is_healthy, where (`HOPPER_HEALTHY`, `WALKER2D_HEALTHY`)
  Hopper:   all(-100 < concat(qpos[2:], qvel) < 100), 0.7 < z, -0.2 < angle < 0.2;
  Walker2d: 0.8 < z < 2.0, -1 < angle < 1;
  (z = qpos[1], angle = qpos[2], unclipped velocities, strict inequalities);
- truncation after 1000 steps (by `envs.core.Environment`);
- reset: qpos = qpos0 + U(-5e-3, 5e-3), qvel = U(-5e-3, 5e-3), per component.

Sparse variants (the thesis's, docs/architecture.md), same dynamics and termination, only the reward weights
differ (they are the env's params, so a dense and a sparse env share one compiled
step when params are passed explicitly):

- `sparse_hopper`: forward-velocity reward only (healthy reward 0, control cost 0);
- `sparse_walker2d`: Walker2d-v5's reward minus its alive bonus, i.e. healthy reward
  0 (v5's bonus is 1.0 * is_healthy, so this is forward reward - control cost on
  every step, the terminating one included).

Termination on observations (`EnvSpec.termination_on_obs`, for the transitions a state model
imagines, which are observations, not states): the same healthy ranges read from the
observation concat(qpos[1:], clip(qvel, -10, 10)), obs[0] = z, obs[1] = angle, obs[1:nq-1] =
qpos[2:] (`UnhealthyObservation`). Walker2d's is exactly the env's test. Hopper's also ends on
|qvel| >= 100, which the clipped observation cannot show (it holds ±10 at most), so on such a
state the observation's test says healthy where the env terminates: the one place they differ.
HalfCheetah never terminates and has none.

Env state (`MujocoState`) is only qpos, qvel and the solver warm start
(qacc_warmstart, carried across steps as MuJoCo C does in mjData). Everything else
in mjx.Data is recomputed from these by `mjx.step`'s first forward pass, so each step
rebuilds the full mjx.Data from a constant template: reset is exact and cheap (no
forward pass) and the state pytree stays small for vmap, jnp.where auto-reset and
replay buffers. `env.state_from(qpos, qvel)` builds a state from given positions and
velocities (used by the fidelity tests against Gymnasium).

Solver (Newton, MuJoCo's default; only the iteration caps change). MuJoCo's defaults
(100 iterations, 50 line-search iterations) make MJX on CPU ~2x slower;
MJX's solver still stops early at the tolerance, so a cap only costs when a state
needs it (under vmap: when any batch member needs it). Measured with JAX x64 against
Gymnasium's MuJoCo C (default solver), random full-range actions, fixed seeds:

- Hopper: (3, 6) and (4, 8) match MuJoCo C to ~1e-14 over 60 env steps, (2, 4)
  drifts by 1e-4 by step 30. We use (4, 8): over 16
  seeds x 100 steps the error stays below 1.1e-7 for 50 steps (it grows to 7e-5 by
  step 100, long after the hopper has fallen, on 3 of 16 seeds).
- Walker2d: (4, 8) matches on most trajectories but not all: one double-foot
  contact needed more iterations and the state jumped by 0.13 (also in float64);
  (3, 6) drifts by 1e-3, (2, 4) by 1e-1. (6, 12) matches to ~1e-14 on that case
  and to 3e-7 over 16 seeds x 100 steps. We use (6, 12).

Integration: `rk4_step` below, MuJoCo's RK4 with MJX's arithmetic written as one
loop over the four stages, so each compiled program holds one forward pass instead of
`mjx.step`'s four (half the compile time). With JAX x64 it matches MuJoCo C
(default solver) to 2e-14 (Hopper) and 3e-12 (Walker2d) over 8 seeds x 60 env steps
of random full-range actions. With the physics as one loop kernel
(`possjax.devices`, `possjax.cpu_linalg`), on 8 other seeds (numpy seeds 0-7, reset
noise U(+-5e-3), random full-range actions, 60 env steps): 5.5e-8 (Hopper) and 1.5e-12
(Walker2d), and for Hopper the same also with MuJoCo's default solver caps.

In float32 (our default) round-off keeps MJX within ~2e-5 of MuJoCo C on Hopper's
observations and within 1.6e-4 * max(1, |x|) on Walker2d's (its light, low-armature
legs have joint velocities up to ~30, and its contacts amplify round-off); rewards
agree to ~1e-5, termination steps exactly (tests/test_mujoco.py).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import NamedTuple

# Headless Linux: let mujoco.Renderer use EGL (must be chosen before mujoco is first
# imported; an explicit MUJOCO_GL or a display wins).
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import forward as mjx_forward  # MJX's RK4 pieces (see `rk4_step`)
from mujoco.mjx._src import scan as mjx_scan

from possjax.envs.core import EnvSpec, Environment, TimeLimitState

ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")
FRAME_SKIP = 4
RESET_NOISE_SCALE = 5e-3
MAX_EPISODE_STEPS = 1000

# name -> (iterations, ls_iterations) of the Newton solver; see the module docstring.
SOLVER = {
    "hopper": (4, 8),
    "walker2d": (6, 12),
    "half_cheetah": (4, 8),
}


class HealthyRanges(NamedTuple):
    """A planar walker's healthy test, Gymnasium v5's ranges: open intervals (low, high), None for an open end."""

    z: tuple[float | None, float | None]  # torso height qpos[1]
    angle: tuple[float | None, float | None]  # torso angle qpos[2]
    state: tuple[float, float] | None = None  # every entry of concat(qpos[2:], qvel); None: not tested


HOPPER_HEALTHY = HealthyRanges(z=(0.7, None), angle=(-0.2, 0.2), state=(-100.0, 100.0))
WALKER2D_HEALTHY = HealthyRanges(z=(0.8, 2.0), angle=(-1.0, 1.0))


def within(x: jax.Array, bounds: tuple) -> jax.Array:
    """low < x < high, elementwise; an end that is None is not tested."""
    low, high = bounds
    inside = jnp.ones(jnp.shape(x), jnp.bool_)
    if low is not None:
        inside = inside & (low < x)
    if high is not None:
        inside = inside & (x < high)
    return inside


def healthy(ranges: HealthyRanges, z: jax.Array, angle: jax.Array, rest: jax.Array) -> jax.Array:
    """`ranges`' test on the height, the angle and `rest` [..., k] (the entries `ranges.state` bounds)."""
    ok = within(z, ranges.z) & within(angle, ranges.angle)
    if ranges.state is not None:
        ok = jnp.all(within(rest, ranges.state), axis=-1) & ok
    return ok


@dataclass(frozen=True)
class UnhealthyObservation:
    """The termination test of `ranges` on an observation [..., d] laid out as concat(qpos[1:], clipped qvel):
    True where the walker is unhealthy. `joints` = nq - 2 entries after the height are qpos[2:], the angle first;
    the velocities are not tested (see the module docstring)."""

    ranges: HealthyRanges
    joints: int

    def __call__(self, obs: jax.Array) -> jax.Array:
        return ~healthy(self.ranges, obs[..., 0], obs[..., 1], obs[..., 1:1 + self.joints])


class MujocoParams(NamedTuple):
    """Reward weights (v5 names); dense and sparse variants differ only here."""

    forward_reward_weight: float = 1.0
    healthy_reward: float = 1.0
    ctrl_cost_weight: float = 1e-3


class MujocoState(NamedTuple):
    qpos: jax.Array  # float32[nq]
    qvel: jax.Array  # float32[nv]
    qacc_warmstart: jax.Array  # float32[nv], solver warm start carried across steps


class MujocoEnv(Environment):
    """A planar MJX locomotion env with Gymnasium v5's obs, reward and termination."""

    INTEGRATOR = mujoco.mjtIntegrator.mjINT_RK4  # what `physics` steps with (rk4_step); Gymnasium's model has it
    # No YNNPACK dot fusions in programs that step MJX: the Newton solver's Hessian J^T D J (6 x 38 x 6 on
    # Hopper) would become one, a library call that keeps the whole physics step from compiling into a
    # single loop kernel (possjax.devices.CPU_XLA_FLAGS): 607 instead of 4,377 env-steps/s, one env, one device.
    # The networks' dots in those programs then use XLA's own dot emitter.
    xla_options = {"xla_cpu_experimental_ynn_fusion_type": ""}
    HEALTHY: HealthyRanges | None = None  # the healthy test; None: the env never terminates

    def __init__(self, name: str, xml: str, params: MujocoParams, solver: tuple[int, int] | None):
        mj_model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, xml))
        if mj_model.opt.integrator != self.INTEGRATOR:
            raise ValueError(f"{xml}: {type(self).__name__}.physics steps with {self.INTEGRATOR.name}, "
                             f"the model asks for {mujoco.mjtIntegrator(mj_model.opt.integrator).name}")
        if solver is not None:
            mj_model.opt.iterations, mj_model.opt.ls_iterations = solver
        self.mj_model = mj_model  # MuJoCo C model (rendering, reference checks)
        self.model = mjx.put_model(mj_model)  # constant of the env object
        self._data0 = mjx.make_data(self.model)  # template; fields recomputed every step
        self._init_qpos = np.asarray(mj_model.qpos0, np.float32)
        self.dt = float(mj_model.opt.timestep) * FRAME_SKIP
        self._params = params
        nq, nu = mj_model.nq, mj_model.nu
        self.spec = EnvSpec(
            name=name,
            obs_shape=(nq - 1 + mj_model.nv,),
            max_episode_steps=MAX_EPISODE_STEPS,
            action_low=(-1.0,) * nu,
            action_high=(1.0,) * nu,
            termination_on_obs=None if self.HEALTHY is None else UnhealthyObservation(self.HEALTHY, nq - 2),
        )

    @property
    def default_params(self) -> MujocoParams:
        return self._params

    # --- helpers --------------------------------------------------------------
    def state_from(self, qpos, qvel) -> MujocoState:
        """Env state (no time counter) at the given qpos / qvel, cold solver warm start."""
        qpos = jnp.asarray(qpos, jnp.float32)
        qvel = jnp.asarray(qvel, jnp.float32)
        return MujocoState(qpos, qvel, jnp.zeros_like(qvel))

    def obs(self, state: MujocoState) -> jax.Array:
        return jnp.concatenate([state.qpos[1:], jnp.clip(state.qvel, -10.0, 10.0)]).astype(jnp.float32)

    def is_healthy(self, state: MujocoState) -> jax.Array:
        """`HEALTHY`'s test on the physical state, unclipped velocities included (the spec's
        `termination_on_obs` is the same test on the observation)."""
        if self.HEALTHY is None:
            return jnp.bool_(True)
        return healthy(self.HEALTHY, state.qpos[1], state.qpos[2], jnp.concatenate([state.qpos[2:], state.qvel]))

    def physics(self, state: MujocoState, action: jax.Array) -> MujocoState:
        """FRAME_SKIP MJX steps with ctrl = action."""
        data = self._data0.replace(
            qpos=state.qpos,
            qvel=state.qvel,
            qacc_warmstart=state.qacc_warmstart,
            ctrl=jnp.asarray(action, jnp.float32),
        )

        def substep(d, _):
            return rk4_step(self.model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=FRAME_SKIP)
        return MujocoState(data.qpos, data.qvel, data.qacc_warmstart)

    # --- Environment ------------------------------------------------------------
    def reset_env(self, key, params):
        k_pos, k_vel = jax.random.split(key)
        nq, nv = self._init_qpos.shape[0], self.mj_model.nv
        r = RESET_NOISE_SCALE
        qpos = self._init_qpos + jax.random.uniform(k_pos, (nq,), jnp.float32, -r, r)
        qvel = jax.random.uniform(k_vel, (nv,), jnp.float32, -r, r)
        state = self.state_from(qpos, qvel)
        return self.obs(state), state

    def step_env(self, key, env_state, action, params):
        action = jnp.asarray(action, jnp.float32)
        next_state = self.physics(env_state, action)
        x_velocity = (next_state.qpos[0] - env_state.qpos[0]) / self.dt
        healthy = self.is_healthy(next_state)
        reward = (
            params.forward_reward_weight * x_velocity
            + params.healthy_reward * healthy.astype(jnp.float32)
            - params.ctrl_cost_weight * jnp.sum(jnp.square(action))
        )
        return self.obs(next_state), next_state, reward.astype(jnp.float32), ~healthy

    def render(self, state, params=None, width: int = 480, height: int = 480, camera: str = "track"):
        """RGB uint8 (height, width, 3) frame via mujoco.Renderer (needs an OpenGL
        backend: set MUJOCO_GL=egl or osmesa when headless)."""
        one = jax.tree.map(lambda x: np.asarray(x)[None], state)
        return self.render_frames(one, params, width, height, camera)[0]

    def render_frames(self, states, params=None, width: int = 480, height: int = 480, camera: str = "track"):
        """Frames of a sequence of states (a leading time axis) with one mujoco.Renderer: setting one up takes
        about 0.4 s, far longer than a frame."""
        s = states.env_state if isinstance(states, TimeLimitState) else states
        data = mujoco.MjData(self.mj_model)
        frames = []
        with mujoco.Renderer(self.mj_model, height=height, width=width) as renderer:
            for qpos, qvel in zip(np.asarray(s.qpos, np.float64), np.asarray(s.qvel, np.float64)):
                data.qpos[:], data.qvel[:] = qpos, qvel
                mujoco.mj_forward(self.mj_model, data)
                renderer.update_scene(data, camera=camera)
                frames.append(renderer.render().copy())
        return frames


class Hopper(MujocoEnv):
    """Hopper-v5 (v5 healthy_state_range, healthy_z_range, healthy_angle_range)."""

    HEALTHY = HOPPER_HEALTHY

    def __init__(self, name="hopper", params=MujocoParams(), solver=SOLVER["hopper"]):
        super().__init__(name, "hopper.xml", params, solver)


class Walker2d(MujocoEnv):
    """Walker2d-v5 (v5 healthy_z_range and healthy_angle_range)."""

    HEALTHY = WALKER2D_HEALTHY

    def __init__(self, name="walker2d", params=MujocoParams(), solver=SOLVER["walker2d"]):
        super().__init__(name, "walker2d.xml", params, solver)


# Classic RK4 as a loop over its four stages. Stage 0 (a = 0) evaluates the
# dynamics at the current state, the forward pass `mjx.step` makes before calling
# `mjx_forward.rungekutta4`; stages 1-3 are that function's (a = 1/2, 1/2, 1).
_RK4_STAGE_A = np.array([0.0, 0.5, 0.5, 1.0])  # float64 here; the arrays take the physics dtype
_RK4_STAGE_B = np.array([1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0])


def rk4_step(model: mjx.Model, d: mjx.Data) -> mjx.Data:
    """One physics step, the same arithmetic as `mjx.step` with the RK4 integrator.

    `mjx.step` calls `mjx.forward` once and then three times inside a scan that MJX
    unrolls, so a program holds four copies of the whole forward pass (collision,
    constraints, solver). Here the four evaluations are one `lax.scan` over the
    stages, so one copy: half the compile time of every MuJoCo program, at
    the same run time. Each stage does what MJX's stage does: intermediate state
    x0 + a * dt * k_prev, a forward pass, and the B-weighted sums of velocity,
    acceleration and activation rate; the step ends with MJX's own `_advance`.
    """
    d0 = d
    dt = model.opt.timestep
    times = d0.time + jnp.asarray(_RK4_STAGE_A) * dt
    integrate = lambda *args: mjx_forward._integrate_pos(*args, dt=dt)  # noqa: E731

    def stage(carry, x):
        sums, k, d = carry
        a, b, t = x
        k_qvel, k_qacc, k_act_dot = k
        qpos = mjx_scan.flat(model, integrate, "jqv", "q", model.jnt_type, d0.qpos, a * k_qvel)
        act = d0.act + (a * k_act_dot) * dt
        qvel = d0.qvel + (a * k_qacc) * dt
        d = mjx_forward.forward(model, d.replace(qpos=qpos, qvel=qvel, act=act, time=t))
        k = (qvel, d.qacc, d.act_dot)
        sums = jax.tree.map(lambda s, y: s + b * y, sums, k)
        return (sums, k, d), None

    zeros = (jnp.zeros_like(d0.qvel), jnp.zeros_like(d0.qacc), jnp.zeros_like(d0.act_dot))
    stages = (jnp.asarray(_RK4_STAGE_A), jnp.asarray(_RK4_STAGE_B), times)
    (sums, _, d1), _ = jax.lax.scan(stage, (zeros, zeros, d0), stages)
    qvel, qacc, act_dot = sums
    d = d1.replace(qpos=d0.qpos, qvel=d0.qvel, act=d0.act, time=d0.time)
    return mjx_forward._advance(model, d, act_dot, qacc, qvel)


SPARSE_HOPPER_PARAMS = MujocoParams(forward_reward_weight=1.0, healthy_reward=0.0, ctrl_cost_weight=0.0)
SPARSE_WALKER2D_PARAMS = MujocoParams(forward_reward_weight=1.0, healthy_reward=0.0, ctrl_cost_weight=1e-3)


def make_hopper() -> Hopper:
    return Hopper()


def make_sparse_hopper() -> Hopper:
    return Hopper(name="sparse_hopper", params=SPARSE_HOPPER_PARAMS)


def make_walker2d() -> Walker2d:
    return Walker2d()


def make_sparse_walker2d() -> Walker2d:
    return Walker2d(name="sparse_walker2d", params=SPARSE_WALKER2D_PARAMS)


# ------------------------------------------------------------------ HalfCheetah
# Gymnasium's HalfCheetah-v5 (`envs/assets/half_cheetah.xml`, a verbatim copy of its
# `half_cheetah.xml`: Euler integrator, timestep 0.01 s), the thesis code's third
# MuJoCo task (`custom_env.py`). It differs from Hopper/Walker2d in exactly these:
# 5 frames per env step (dt = 0.05 s), observation concat(qpos[1:], qvel) with no
# velocity clip (17 floats), reward = forward_reward_weight * x_velocity
# - 0.1 * sum(action²) (no healthy reward), never terminates (truncation after 1000
# steps), reset qpos = qpos0 + U(-0.1, 0.1), qvel = 0.1 * N(0, 1) per component.
# `sparse_half_cheetah`: the forward reward only, no control cost (the code's SparseHalfCheetah).
# Solver caps, measured as for Hopper/Walker2d above (JAX x64 against Gymnasium's MuJoCo C with its
# default solver, 16 seeds x 100 steps of full-range random actions from v5's reset distribution):
# (4, 8) matches to 1.4e-13 at step 10 and 6.4e-11 at step 30, exactly as (6, 12) and MJX with
# MuJoCo's defaults (100, 50) do to every printed digit (the later growth, 4e-6 at step 60, is the
# cheetah's chaotic dynamics amplifying round-off, the same for every cap); (3, 6) is off by 2.4e-3 at
# step 10 and (2, 4) by 0.11. We use (4, 8). In float32 round-off grows to ~1e-4 in 10 full-range
# random steps and a contact then differs a few steps later; tests/test_mujoco.py uses half-range actions.

HALF_CHEETAH_FRAME_SKIP = 5
HALF_CHEETAH_RESET_NOISE = 0.1


class HalfCheetah(MujocoEnv):
    """HalfCheetah-v5 with Gymnasium's default arguments."""

    INTEGRATOR = mujoco.mjtIntegrator.mjINT_EULER  # one forward pass per mjx.step: nothing to unroll
    HEALTHY = None  # HalfCheetah-v5 never terminates

    def __init__(self, name="half_cheetah", params=MujocoParams(healthy_reward=0.0, ctrl_cost_weight=0.1),
                 solver=SOLVER["half_cheetah"]):
        super().__init__(name, "half_cheetah.xml", params, solver)
        self.dt = float(self.mj_model.opt.timestep) * HALF_CHEETAH_FRAME_SKIP

    def obs(self, state):
        return jnp.concatenate([state.qpos[1:], state.qvel]).astype(jnp.float32)

    def physics(self, state, action):
        data = self._data0.replace(qpos=state.qpos, qvel=state.qvel, qacc_warmstart=state.qacc_warmstart,
                                   ctrl=jnp.asarray(action, jnp.float32))
        data, _ = jax.lax.scan(lambda d, _: (mjx.step(self.model, d), None), data, None,
                               length=HALF_CHEETAH_FRAME_SKIP)
        return MujocoState(data.qpos, data.qvel, data.qacc_warmstart)

    def reset_env(self, key, params):
        k_pos, k_vel = jax.random.split(key)
        nq, nv, r = self._init_qpos.shape[0], self.mj_model.nv, HALF_CHEETAH_RESET_NOISE
        qpos = self._init_qpos + jax.random.uniform(k_pos, (nq,), jnp.float32, -r, r)
        state = self.state_from(qpos, r * jax.random.normal(k_vel, (nv,), jnp.float32))
        return self.obs(state), state


SPARSE_HALF_CHEETAH_PARAMS = MujocoParams(forward_reward_weight=1.0, healthy_reward=0.0, ctrl_cost_weight=0.0)


def make_half_cheetah() -> HalfCheetah:
    return HalfCheetah()


def make_sparse_half_cheetah() -> HalfCheetah:
    return HalfCheetah(name="sparse_half_cheetah", params=SPARSE_HALF_CHEETAH_PARAMS)
