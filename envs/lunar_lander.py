"""LunarLander-v3 (discrete) in pure JAX, and SparseLunarLander.

Design choice: a purpose-built rigid-body solver, not jax2d
-----------------------------------------------------------
The scene is tiny and fixed: one dynamic hull, two dynamic legs hinged to it by
revolute joints (motor + limits), and a static ground polyline of 10 segments.  A
general engine (jax2d) carries arrays of generic shapes, joints and contact pairs for
every env copy and solves all of them every step; its compile is large and its
per-step cost is set by the general case.  Here the three bodies are unpacked into
scalars and every constraint is written out once, so a world step is a handful of
elementwise XLA loops that vmap over thousands of copies.  Fidelity comes from
keeping Box2D 2.3's model (what pybox2d 2.3.10 wraps) where it matters for this
scene:

* semi-implicit Euler, dt = 1/50 s, gravity -10 on every body, the reset push
  as a force on the hull centre, engine impulses at Gymnasium's engine points
  with its dispersion noise (the hull polygon's origin vs centre of mass is kept:
  observations use the origin, velocities are centre-of-mass velocities);
* masses/inertias from the same polygon, boxes and densities (hull 4.82, legs 0.071);
* Box2D's joint semantics: limit states decided at the start of the step,
  motor impulse clamped to 40 N m * dt with target speed -+0.3 rad/s, one-sided
  limit impulses, warm starting of motor, limit and contact impulses;
* Box2D's contact model: skin radius 0.01 per shape (touch below 0.02),
  friction sqrt(0.2 * 0.1), no restitution, friction rows before normal rows;
* contacts found at the start of the step from the positions the previous
  step ended with (Box2D's Collide()), so the leg-contact observation and the
  crash flag have Gymnasium's one-step timing.

Where we depart from Box2D, and why:

* Box2D iterates the hinge point constraints with everything else (180
  velocity / 60 position iterations in Gymnasium); with a 68:1 hull/leg mass
  ratio that converges slowly, and at 12 iterations the legs sagged and the
  heuristic lander crashed (58-68 % landings instead of 98 %).  We eliminate the
  hinge points exactly: velocities live in joint space (hull vx, vy, w and the two
  hinge rates); the body velocities are projected onto it (momentum preserving),
  and only motors, limits and foot contacts (12 rows) are solved by projected
  Gauss-Seidel, VELOCITY_ITERATIONS times.  Positions are integrated in joint
  space (the hinges stay closed) and Box2D's position targets (feet out of the
  ground down to the slop, limits back within their slop, both clamped per step)
  are met by POSITION_ITERATIONS of a linearised projected Gauss-Seidel.
* Leg contacts: the two far corners (feet) of each leg box against the line of
  the ground segment under them, identified by corner for warm starting (Box2D's
  edge-polygon manifold picks the same two corners in practice).
* The hull never gets a contact response: any hull contact ends the episode
  in that very step (Gymnasium's game_over), so only its detection matters: hull
  vertices against the segments and ground vertices against the hull faces, with
  Box2D's touching distance 0.02.
* Reset: Gymnasium's reset ends with one step(noop) while the legs are still
  being snapped into their limits; we start the legs at their limits and do that
  first step in closed form (the assembly moves as one rigid body, which is what
  the converged solver gives; tests/test_lunar_lander.py checks it against the
  solver).  This keeps the auto-reset that the base class runs every step cheap.
* "At rest" (Box2D's island falling asleep) is emulated as Box2D decides it:
  hull and both legs have |v| <= 0.01 and |w| <= 2 deg/s for 25 consecutive steps
  (0.5 s time-to-sleep); sleeping bodies get zero velocities, so the final
  observation shows zero speed, as Gymnasium's does.
* The time limit (1000) is the base class's truncation.

Measured against Gymnasium (tests/test_lunar_lander.py): with the engines' noise
off, free flight from the same state matches Gymnasium's to 1e-4 over 40 steps,
legs included.  Heuristic controller, 200 episodes: we land 90 % (Gymnasium 93 %),
mean return 227 (245); random actions: mean return -175 (-196), mean length 94 (93).
Episodes that land score the same; the gap is a few more slides/tip-overs after
fast touchdowns (the contact model above is where we differ from Box2D).

SparseLunarLander (the thesis's sparse reward, as possjax reads it): reward -0.04*sqrt(x^2+y^2) - 0.02*(|vx|+|vy|)
on the observed values each step; on a terminating step the reward is replaced
by +1 if the lander came to rest and -1 otherwise (crash or |x| >= 1), the
same way the dense variant replaces the shaping reward by +-100
(`terminal_reward="rest"`). The thesis's code (`custom_env.py`) pays the
opposite, +1 if the lander is still awake (a crash or leaving the screen) and -1
if it came to rest, against its own docstring; `terminal_reward="awake"` is that.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from possjax.envs.core import EnvSpec, Environment

# ---------------------------------------------------------------- constants
FPS = 50
DT = 1.0 / FPS
SCALE = 30.0
VIEWPORT_W, VIEWPORT_H = 600, 400
W = VIEWPORT_W / SCALE  # 20 world units wide
H = VIEWPORT_H / SCALE  # 13.33 world units high
CHUNKS = 11
HELIPAD_Y = H / 4
HELIPAD_X1 = W / (CHUNKS - 1) * (CHUNKS // 2 - 1)
HELIPAD_X2 = W / (CHUNKS - 1) * (CHUNKS // 2 + 1)
CHUNK_X = np.array([W / (CHUNKS - 1) * i for i in range(CHUNKS)], np.float32)

MAIN_ENGINE_POWER = 13.0
SIDE_ENGINE_POWER = 0.6
INITIAL_RANDOM = 1000.0
MAIN_ENGINE_Y = 4 / SCALE
SIDE_ENGINE_AWAY = 12 / SCALE
SIDE_ENGINE_HEIGHT = 14 / SCALE
SIDE_ENGINE_TIP = 17 / SCALE  # Gymnasium offsets the side engine by 17 (not 14) along the tip
LEG_AWAY, LEG_DOWN = 20 / SCALE, 18 / SCALE
LEG_HW, LEG_HH = 2 / SCALE, 8 / SCALE  # half width / half height of a leg box
LEG_SPRING_TORQUE = 40.0
DISPERSION = 1.0  # engine-point noise scale (1 = Gymnasium; 0 is used by fidelity checks)
LEG_MOTOR_SPEED = (-0.3, 0.3)  # legs[0] is i=-1, legs[1] is i=+1
# Joint limits in Gymnasium are on the joint angle, which pybox2d measures from the
# reference angle the legs were created with (i * 0.05): in terms of the leg angle
# relative to the hull they are [0.4, 0.9] - 0.05 and [-0.9, -0.4] + 0.05.
LEG_LIMITS = ((0.35, 0.85), (-0.85, -0.35))
# Relative leg angles right after Gymnasium's reset: Box2D's first step snaps the
# misplaced legs onto their hinges, leaving them at these angles (measured over 20
# seeds: +0.4926 / -0.4915, spread 0.0014, relative angular velocity 0); the motors
# then swing them down to the limits at 0.3 rad/s.
LEG_INIT_ANGLES = (0.4926, -0.4915)
HULL_POLY = np.array([(-14, 17), (-17, 0), (-17, -10), (17, -10), (17, 0), (14, 17)], np.float64) / SCALE
HULL_DENSITY, LEG_DENSITY = 5.0, 1.0
FRICTION_HULL, FRICTION_LEG, FRICTION_GROUND = 0.1, 0.2, 0.1  # leg uses Box2D's default 0.2
MU_LEG = math.sqrt(FRICTION_LEG * FRICTION_GROUND)

# Box2D 2.3 settings (b2Settings.h)
LINEAR_SLOP = 0.005
ANGULAR_SLOP = 2.0 / 180.0 * math.pi
POLYGON_RADIUS = 2.0 * LINEAR_SLOP  # skin of every polygon and edge
TOUCH = 2.0 * POLYGON_RADIUS  # shapes touch when closer than both skins
MAX_LINEAR_CORRECTION = 0.2
MAX_ANGULAR_CORRECTION = 8.0 / 180.0 * math.pi
LINEAR_SLEEP_TOL = 0.01
ANGULAR_SLEEP_TOL = 2.0 / 180.0 * math.pi
SLEEP_STEPS = 25  # 0.5 s time-to-sleep at 50 Hz (float32 sum of 0.02 reaches 0.5 at 25)

VELOCITY_ITERATIONS = 12
POSITION_ITERATIONS = 3
# XLA-CPU code-shape knobs (measured on 2 shared cores; results identical either way):
# optimization barriers between Gauss-Seidel rows stop XLA from fusing - and thereby
# duplicating - the whole sequential chain into every output (without them a step
# compiled for minutes and ran ~10x slower); gathers beat one-hot selects for the
# ground lookup in the full auto-resetting step.
USE_BARRIERS = True
FINE_BARRIERS = True
USE_ONEHOT = False


def _polygon_mass(poly: np.ndarray, density: float):
    """Mass, centroid and inertia about the centroid of a convex polygon."""
    p, q = poly, np.roll(poly, -1, axis=0)
    cr = p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]
    area = 0.5 * cr.sum()
    centroid = ((p + q) * cr[:, None]).sum(0) / (6.0 * area)
    j_origin = (cr * ((p * p).sum(1) + (p * q).sum(1) + (q * q).sum(1))).sum() / 12.0
    mass = density * area
    inertia = density * j_origin - mass * float(centroid @ centroid)
    return float(mass), centroid.astype(np.float64), float(inertia)


HULL_MASS, HULL_CENTER, HULL_INERTIA = _polygon_mass(HULL_POLY, HULL_DENSITY)
LEG_POLY = np.array([(-LEG_HW, -LEG_HH), (LEG_HW, -LEG_HH), (LEG_HW, LEG_HH), (-LEG_HW, LEG_HH)])
LEG_MASS, _, LEG_INERTIA = _polygon_mass(LEG_POLY, LEG_DENSITY)
N_CORNERS = 2
# contact candidates: the two far corners of each leg (its feet); the near corners sit
# under the hull, which would touch the ground (and end the episode) first
FEET = LEG_POLY[:N_CORNERS]
N_FEET = len(FEET)
INV_M = (1.0 / HULL_MASS, 1.0 / LEG_MASS, 1.0 / LEG_MASS)
INV_I = (1.0 / HULL_INERTIA, 1.0 / LEG_INERTIA, 1.0 / LEG_INERTIA)
# hull polygon relative to the centre of mass (the frame the solver works in)
HULL_LOCAL = (HULL_POLY - HULL_CENTER).astype(np.float32)
# joint anchors in each body's centre-of-mass frame
ANCHOR_A = tuple((-HULL_CENTER).tolist())  # hull origin
ANCHOR_B = ((-LEG_AWAY, LEG_DOWN), (LEG_AWAY, LEG_DOWN))


# ------------------------------------------------------------------ state
@struct.dataclass
class LunarLanderParams:
    gravity: float = -10.0
    main_engine_power: float = MAIN_ENGINE_POWER
    side_engine_power: float = SIDE_ENGINE_POWER
    initial_random: float = INITIAL_RANDOM


@struct.dataclass
class LunarLanderState:
    pos: jax.Array  # f32[3, 2] centre-of-mass positions: hull, legs[0], legs[1]
    angle: jax.Array  # f32[3]
    vel: jax.Array  # f32[3, 2] centre-of-mass velocities
    omega: jax.Array  # f32[3]
    joint_impulse: jax.Array  # f32[2, 3] accumulated point (x, y) and limit (z) impulses
    motor_impulse: jax.Array  # f32[2]
    limit_state: jax.Array  # i32[2]: 0 inactive, 1 at lower, 2 at upper
    contact_impulse: jax.Array  # f32[2, N_FEET, 2] normal, tangent per leg foot (warm start)
    ground_y: jax.Array  # f32[11] terrain height at CHUNK_X
    leg_contact: jax.Array  # bool[2] (as last observed)
    sleep_steps: jax.Array  # i32 consecutive steps with every body below the sleep tolerances
    prev_shaping: jax.Array  # f32
    last_action: jax.Array  # i32 (for rendering the flames)


# ---------------------------------------------------------------- helpers
def _rot(a, v):
    c, s = jnp.cos(a), jnp.sin(a)
    return c * v[0] - s * v[1], s * v[0] + c * v[1]


def _barrier(x):
    return jax.lax.optimization_barrier(x) if USE_BARRIERS else x


def _cross_vv(r, p):
    return r[0] * p[1] - r[1] * p[0]


def _segments(ground_y):
    """Start points, upward unit normals of the 10 ground segments."""
    x0, x1 = CHUNK_X[:-1], CHUNK_X[1:]
    y0, y1 = ground_y[:-1], ground_y[1:]
    dx, dy = x1 - x0, y1 - y0
    inv = jax.lax.rsqrt(dx * dx + dy * dy)
    return y0, -dy * inv, dx * inv


def _ground_sep(px, py, ground_y):
    """Distance of points above the line of the ground segment under them.

    Returns (raw separation, normal x, normal y, segment start x, y, inside world)."""
    y0, nx, ny = _segments(ground_y)
    k = jnp.clip(jnp.floor(px / (W / (CHUNKS - 1))).astype(jnp.int32), 0, CHUNKS - 2)
    # one-hot selection instead of a gather: stays inside elementwise fusions on CPU
    hot = k[..., None] == jnp.arange(CHUNKS - 1)

    def pick(v):
        return jnp.sum(jnp.where(hot, v, 0.0), axis=-1)

    if USE_ONEHOT:
        sx, sy, nkx, nky = pick(jnp.asarray(CHUNK_X[:-1])), pick(y0), pick(nx), pick(ny)
    else:
        sx = jnp.asarray(CHUNK_X[:-1])[k]
        sy, nkx, nky = y0[k], nx[k], ny[k]
    sep = nkx * (px - sx) + nky * (py - sy)
    inside = (px >= 0.0) & (px <= W)
    return sep, nkx, nky, sx, sy, inside


def _hull_touches_ground(cx, cy, a, ground_y):
    """Box2D's touching test of the hull polygon against the ground polyline."""
    loc = jnp.asarray(HULL_LOCAL)
    vx, vy = _rot(a, (loc[:, 0], loc[:, 1]))
    vx, vy = vx + cx, vy + cy
    sep, *_, inside = _ground_sep(vx, vy, ground_y)
    vert_hit = jnp.any((sep < TOUCH) & inside)
    # ground vertices against the hull faces (signed distance to a convex polygon)
    gx = jnp.asarray(CHUNK_X) - cx
    gy = ground_y - cy
    lx, ly = _rot(-a, (gx, gy))  # in hull frame
    e = np.roll(HULL_LOCAL, -1, axis=0) - HULL_LOCAL
    en = np.stack([e[:, 1], -e[:, 0]], 1)  # outward normals (polygon is CCW)
    en = en / np.linalg.norm(en, axis=1, keepdims=True)
    d = (lx[:, None] - HULL_LOCAL[None, :, 0]) * en[None, :, 0] + (ly[:, None] - HULL_LOCAL[None, :, 1]) * en[None, :, 1]
    face_hit = jnp.any(jnp.max(d, axis=1) < TOUCH)
    return vert_hit | face_hit


def _leg_vertices(cx, cy, a):
    loc = FEET.astype(np.float32)
    vx, vy = _rot(a, (jnp.asarray(loc[:, 0]), jnp.asarray(loc[:, 1])))
    return vx + cx, vy + cy


def _cholesky5(M):
    """Cholesky factor (lists of scalars) of a 5x5 symmetric positive definite matrix."""
    n = len(M)
    L = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i][j]
            for k in range(j):
                if isinstance(L[i][k], float) and L[i][k] == 0.0:
                    continue
                acc = acc - L[i][k] * L[j][k]
            L[i][j] = jnp.sqrt(acc) if i == j else acc / L[j][j]
    return L


def _chol_solve(L, b):
    n = len(L)
    y = [None] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - L[i][k] * y[k]
        y[i] = acc / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc / L[i][i]
    return x


# ------------------------------------------------------- the velocity solver
# q (the joint-space velocity) and geo (each leg's (e, f)) are defined in _joint_geometry.
def _joint_space_cholesky(geo):
    """Cholesky factor of the 5x5 joint-space mass matrix M (hull + both legs)."""
    ml, il, mh, ih = LEG_MASS, LEG_INERTIA, HULL_MASS, HULL_INERTIA
    (e0, f0), (e1, f1) = geo
    M = [[None] * 5 for _ in range(5)]
    M[0][0] = M[1][1] = mh + 2 * ml
    M[1][0] = 0.0
    M[2][0] = ml * (e0[0] + e1[0])
    M[2][1] = ml * (e0[1] + e1[1])
    M[2][2] = ih + 2 * il + ml * (e0[0] ** 2 + e0[1] ** 2 + e1[0] ** 2 + e1[1] ** 2)
    for leg in range(2):
        e, f = geo[leg]
        i = 3 + leg
        M[i][0] = ml * f[0]
        M[i][1] = ml * f[1]
        M[i][2] = ml * (e[0] * f[0] + e[1] * f[1]) + il
        M[i][i] = ml * (f[0] ** 2 + f[1] ** 2) + il
    M[4][3] = 0.0
    for i in range(5):
        for j in range(i + 1, 5):
            M[i][j] = M[j][i]
    return _barrier(_cholesky5(M))


def _project_velocities(bodies, geo, L):
    """Project the current (maximal) velocities: q = M^-1 J^T diag(m) v."""
    ml, il, mh, ih = LEG_MASS, LEG_INERTIA, HULL_MASS, HULL_INERTIA
    vh = bodies[0][3:]
    g = [mh * vh[0], mh * vh[1], ih * vh[2], None, None]
    for leg in range(2):
        e, f = geo[leg]
        vx, vy, w = bodies[leg + 1][3:]
        g[0] = g[0] + ml * vx
        g[1] = g[1] + ml * vy
        g[2] = g[2] + ml * (e[0] * vx + e[1] * vy) + il * w
        g[3 + leg] = ml * (f[0] * vx + f[1] * vy) + il * w
    return _barrier(_chol_solve(L, g))


def _dot5(a, b):
    """a . b over joint-space vectors; entries of `a` that are the literal 0.0 emit no op."""
    out = 0.0
    for x, y in zip(a, b):
        if isinstance(x, float) and x == 0.0:
            continue
        out = out + x * y
    return out


def _add_impulse(q, Wv, lam):
    """q + lam * Wv: the velocity change of impulse lam on a row with Wv = M^-1 J^T."""
    return [qi + wi * lam for qi, wi in zip(q, Wv)]


def _hinge_rows(L):
    """Per leg (Wv, effective mass) of its hinge row (motor and limit share one row)."""
    hinge = []
    for leg in range(2):
        J = [0.0] * 5
        J[3 + leg] = 1.0
        Wv = _chol_solve(L, J)
        hinge.append((Wv, 1.0 / Wv[3 + leg]))
    return hinge


def _contact_rows(geo, cons, L):
    """Foot contact rows: rows[leg][k] = (Jt, Wt, mt, Jn, Wn, mn), tangent then normal."""
    rows = []
    for leg in range(2):
        e, f = geo[leg]
        c = cons[leg]
        leg_rows = []
        for k in range(N_FEET):
            rx, ry = c["rx"][k], c["ry"][k]
            pe = (e[0] - ry, e[1] + rx)  # foot velocity = (q0,q1) + q2*pe + q[3+leg]*pf
            pf = (f[0] - ry, f[1] + rx)
            out = []
            for dx, dy in ((c["tx"][k], c["ty"][k]), (c["nx"][k], c["ny"][k])):
                J = [dx, dy, dx * pe[0] + dy * pe[1], 0.0, 0.0]
                J[3 + leg] = dx * pf[0] + dy * pf[1]
                Wv = _chol_solve(L, J)
                out += [J, Wv, 1.0 / _dot5(J, Wv)]
            leg_rows.append(out)
        rows.append(leg_rows)
    return rows


def _warm_start(q, hinge, rows, cons, limit_state, s):
    """Apply last step's impulses to q; returns q and the impulses (lim, mot, ni, ti)."""
    # warm start with last step's impulses (a limit impulse survives only while its
    # limit stays engaged on the same side, as in Box2D)
    lim, mot, ni, ti = [], [], [], []
    for leg in range(2):
        keep = (limit_state[leg] == s.limit_state[leg]) & (limit_state[leg] != 0)
        lim.append(jnp.where(keep, s.joint_impulse[leg, 2], 0.0))
        mot.append(s.motor_impulse[leg])
        q = _add_impulse(q, hinge[leg][0], lim[leg] + mot[leg])
        act = cons[leg]["active"]
        ni.append([s.contact_impulse[leg, k, 0] * act[k] for k in range(N_FEET)])
        ti.append([s.contact_impulse[leg, k, 1] * act[k] for k in range(N_FEET)])
        for k in range(N_FEET):
            Jt, Wt, mt, Jn, Wn, mn = rows[leg][k]
            q = _add_impulse(q, Wt, ti[leg][k])
            q = _add_impulse(q, Wn, ni[leg][k])
    return q, lim, mot, ni, ti


def _solve_hinges(q, lim, mot, hinge, limit_state):
    """One Gauss-Seidel pass over both hinges: motor (clamped torque), then limit (one-sided)."""
    max_motor = DT * LEG_SPRING_TORQUE
    for leg in range(2):
        Wv, meff = hinge[leg]
        ls = limit_state[leg]
        new = jnp.clip(mot[leg] - meff * (q[3 + leg] - LEG_MOTOR_SPEED[leg]), -max_motor, max_motor)
        q = _add_impulse(q, Wv, new - mot[leg])
        mot[leg] = new
        new = lim[leg] - meff * q[3 + leg]
        new = jnp.where(ls == 1, jnp.maximum(new, 0.0), jnp.where(ls == 2, jnp.minimum(new, 0.0), 0.0))
        q = _add_impulse(q, Wv, new - lim[leg])
        lim[leg] = new
        if FINE_BARRIERS:
            q = list(_barrier(tuple(q)))
    q, lim, mot = _barrier((q, lim, mot))
    return list(q), list(lim), list(mot)


def _solve_leg_contacts(q, ni, ti, leg_rows, act):
    """One Gauss-Seidel pass over a leg's feet: friction rows (cone MU_LEG * normal), then normal rows."""
    for k in range(N_FEET):
        Jt, Wt, mt, Jn, Wn, mn = leg_rows[k]
        maxf = MU_LEG * ni[k]
        new = jnp.clip(ti[k] - mt * _dot5(Jt, q), -maxf, maxf) * act[k]
        q = _add_impulse(q, Wt, new - ti[k])
        ti[k] = new
        if FINE_BARRIERS:
            q = list(_barrier(tuple(q)))
    for k in range(N_FEET):
        Jt, Wt, mt, Jn, Wn, mn = leg_rows[k]
        new = jnp.maximum(ni[k] - mn * _dot5(Jn, q), 0.0) * act[k]
        q = _add_impulse(q, Wn, new - ni[k])
        ni[k] = new
        if FINE_BARRIERS:
            q = list(_barrier(tuple(q)))
    q, ni, ti = _barrier((q, ni, ti))
    return list(q), ni, ti


def _velocity_iteration(carry, hinge, rows, cons, limit_state):
    """One velocity iteration in Box2D's order: joints, then each leg's friction and normal rows."""
    q, lim, mot, ni, ti = carry
    q, lim, mot = list(q), list(lim), list(mot)
    ni, ti = [list(x) for x in ni], [list(x) for x in ti]
    q, lim, mot = _solve_hinges(q, lim, mot, hinge, limit_state)
    for leg in range(2):
        q, ni[leg], ti[leg] = _solve_leg_contacts(q, ni[leg], ti[leg], rows[leg], cons[leg]["active"])
    return tuple(q), tuple(lim), tuple(mot), tuple(map(tuple, ni)), tuple(map(tuple, ti))


def _body_velocities(q, geo):
    """Back to body velocities: (vx, vy, w) of hull, legs[0], legs[1] from q."""
    vels = [(q[0], q[1], q[2])]
    for leg in range(2):
        e, f = geo[leg]
        j = q[3 + leg]
        vels.append((q[0] + q[2] * e[0] + j * f[0], q[1] + q[2] * e[1] + j * f[1], q[2] + j))
    return tuple(vels)


def _solve_velocities(bodies, geo, cons, limit_state, s):
    """Velocity solve in joint space (hull 3 DOF + one hinge angle per leg).

    Box2D resolves the hinge point constraints by iterating them together with
    everything else; with a 68:1 hull/leg mass ratio that converges slowly (a
    converged Box2D needs its 180 iterations).  Here the hinge points are
    eliminated exactly: the maximal velocities are projected (momentum-preserving,
    M-orthogonally) onto the joint-respecting subspace, and only the rows that can
    switch - motors (clamped torque), limits (one-sided) and the foot contacts
    (friction cone, non-penetration) - are solved by projected Gauss-Seidel with
    warm starting, in Box2D's order (joints, then friction, then normal)."""
    L = _joint_space_cholesky(geo)
    q = _project_velocities(bodies, geo, L)
    # rows: hinge rows (motor and limit share one row) and foot contact rows
    hinge = _hinge_rows(L)
    rows = _contact_rows(geo, cons, L)
    rows, hinge = _barrier((rows, hinge))
    q, lim, mot, ni, ti = _warm_start(q, hinge, rows, cons, limit_state, s)

    def vel_iter(_, carry):
        return _velocity_iteration(carry, hinge, rows, cons, limit_state)

    carry = (tuple(q), tuple(lim), tuple(mot), tuple(map(tuple, ni)), tuple(map(tuple, ti)))
    q, lim, mot, ni, ti = jax.lax.fori_loop(0, VELOCITY_ITERATIONS, vel_iter, carry)
    vels = _body_velocities(q, geo)
    jimps = [(0.0, 0.0, lim[leg], mot[leg]) for leg in range(2)]
    cimps = [(ni[leg], ti[leg]) for leg in range(2)]
    return vels, jimps, cimps, dict(q=q, rows=rows, hinge=hinge)


def _assemble(hx, hy, ha, th):
    """Body poses from the hull pose and the two hinge angles (hinges closed)."""
    ax, ay = _rot(ha, ANCHOR_A)
    ax, ay = hx + ax, hy + ay
    poses = [(hx, hy, ha)]
    for leg in range(2):
        la = ha + th[leg]
        dx, dy = _rot(la, ANCHOR_B[leg])
        poses.append((ax - dx, ay - dy, la))
    return poses


# ------------------------------------------------------------ the world step
def _unpack_bodies(s: LunarLanderState):
    """Per body (hull, legs[0], legs[1]) the scalars [x, y, angle, vx, vy, w]."""
    return [
        [s.pos[b, 0], s.pos[b, 1], s.angle[b], s.vel[b, 0], s.vel[b, 1], s.omega[b]] for b in range(3)
    ]


def _leg_contacts(bx, by, ba, ground_y):
    """Contacts of one leg's feet with the ground; returns (per-vertex fields, any foot touches)."""
    vx, vy = _leg_vertices(bx, by, ba)
    sep, nx, ny, sx, sy, inside = _ground_sep(vx, vy, ground_y)
    active = (sep - TOUCH <= 0.0) & inside
    touching = jnp.any(active)
    # contact point: midway between the two skins (Box2D's world manifold)
    px, py = vx - 0.5 * sep * nx, vy - 0.5 * sep * ny
    rx, ry = px - bx, py - by
    tx, ty = ny, -nx
    act = active.astype(jnp.float32)
    fields = dict(active=act, nx=nx, ny=ny, tx=tx, ty=ty, rx=rx, ry=ry, sx=sx, sy=sy)
    # per-vertex scalars: keeps every solver op elementwise on one shape under vmap
    return {name: [v[k] for k in range(N_FEET)] for name, v in fields.items()}, touching


def _collide(bodies, ground_y):
    """Collide(): contacts from the positions the previous step ended with.

    Returns (per leg: dict of per-vertex contact fields, hull touches ground, bool[2] leg contact)."""
    hull_hit = _hull_touches_ground(bodies[0][0], bodies[0][1], bodies[0][2], ground_y)
    cons, leg_contact = [], []
    for leg in range(2):
        c, touching = _leg_contacts(*bodies[leg + 1][:3], ground_y)
        cons.append(c)
        leg_contact.append(touching)
    leg_contact = jnp.stack(leg_contact)
    return _barrier((cons, hull_hit, leg_contact))


def _integrate_velocities(bodies, gravity):
    """Integrate velocities (gravity; forces are only the reset push, folded into v)."""
    return [b[:4] + [b[4] + DT * gravity] + b[5:] for b in bodies]


def _joint_geometry(bodies):
    """Joints: limit states (decided at the start of the step) and each leg's (e, f).

    The reduced (joint-space) velocity coordinates are q = (hull vx, hull vy, hull w,
    leg0 relative w, leg1 relative w).  The hinge point constraints hold exactly in
    these coordinates, so only the limits, the motors and the contacts are iterated
    (see _solve_velocities)."""
    limit_state, geo = [], []
    for leg in range(2):
        A, B = bodies[0], bodies[leg + 1]
        u = _rot(A[2], ANCHOR_A)  # hull centre -> hinge
        d = _rot(B[2], ANCHOR_B[leg])  # leg centre -> hinge
        lower, upper = LEG_LIMITS[leg]
        ang = B[2] - A[2]
        limit_state.append(jnp.where(ang <= lower, 1, jnp.where(ang >= upper, 2, 0)).astype(jnp.int32))
        # leg velocity = (q0, q1) + q2 * e + q[3+leg] * f ; leg w = q2 + q[3+leg]
        geo.append(((d[1] - u[1], u[0] - d[0]), (d[1], -d[0])))
    return limit_state, geo


def _integrate_positions(bodies, q):
    """Integrate positions in joint space (the hinges stay closed by construction).

    Returns the hull pose (x, y, angle) and the two hinge angles (leg relative to hull)."""
    hx, hy, ha = bodies[0][0] + DT * q[0], bodies[0][1] + DT * q[1], bodies[0][2] + DT * q[2]
    th = [bodies[leg + 1][2] - bodies[0][2] + DT * q[3 + leg] for leg in range(2)]
    return hx, hy, ha, th


def _limit_position_row(leg, th, ls, hinge):
    """A hinge limit's position error (back within the slop, clamped per step) and its row."""
    lower, upper = LEG_LIMITS[leg]
    err_low = jnp.clip(lower - th - ANGULAR_SLOP, 0.0, MAX_ANGULAR_CORRECTION)
    err_up = jnp.clip(th - upper - ANGULAR_SLOP, 0.0, MAX_ANGULAR_CORRECTION)
    sign = jnp.where(ls == 2, -1.0, 1.0)
    err = jnp.where(ls == 1, err_low, jnp.where(ls == 2, err_up, 0.0))
    Wv, meff = hinge
    J = [0.0] * 5
    J[3 + leg] = sign
    return err, (J, [sign * w for w in Wv], meff)


def _foot_position_rows(pose, c, leg_rows):
    """A leg's feet: errors (out of the ground down to the slop, clamped per step) and normal rows."""
    bx, by, ba = pose
    vx, vy = _leg_vertices(bx, by, ba)
    errs, jrows = [], []
    for k in range(N_FEET):
        sep = c["nx"][k] * (vx[k] - c["sx"][k]) + c["ny"][k] * (vy[k] - c["sy"][k]) - TOUCH
        errs.append(c["active"][k] * jnp.clip(-(sep + 2 * LINEAR_SLOP), 0.0, MAX_LINEAR_CORRECTION))
        Jt, Wt, mt, Jn, Wn, mn = leg_rows[k]
        jrows.append((Jn, Wn, mn))
    return errs, jrows


def _position_rows(hx, hy, ha, th, limit_state, cons, extra):
    """Position errors and rows (J, M^-1 J^T, effective mass): per leg its limit, then its feet."""
    poses = _assemble(hx, hy, ha, th)
    errs, jrows = [], []
    for leg in range(2):
        err, row = _limit_position_row(leg, th[leg], limit_state[leg], extra["hinge"][leg])
        errs.append(err)
        jrows.append(row)
        foot_errs, foot_rows = _foot_position_rows(poses[leg + 1], cons[leg], extra["rows"][leg])
        errs += foot_errs
        jrows += foot_rows
    return _barrier(errs), jrows


def _position_iteration(carry, jrows, errs):
    """One projected Gauss-Seidel pass over the position rows (joint-space delta, impulses >= 0)."""
    delta, lam = list(carry[0]), list(carry[1])
    for r, (J, Wv, m) in enumerate(jrows):
        jd = _dot5(J, delta)
        new = jnp.maximum(lam[r] + m * (errs[r] - jd), 0.0)
        delta = [d + w * (new - lam[r]) for d, w in zip(delta, Wv)]
        lam[r] = new
        delta, lam = _barrier((delta, lam))
    return tuple(delta), tuple(lam)


def _correct_positions(hx, hy, ha, th, limit_state, cons, extra):
    """Position correction; returns the corrected body poses.

    Box2D's targets (push feet out of the ground down to the slop, put limits back
    within their slop, both clamped per step), solved as one linearised projected
    Gauss-Seidel in joint space instead of Box2D's non-linear iterations over
    maximal coordinates."""
    errs, jrows = _position_rows(hx, hy, ha, th, limit_state, cons, extra)
    lam = [jnp.zeros_like(errs[0])] * len(jrows)
    delta = [jnp.zeros_like(errs[0])] * 5

    def pos_iter(_, carry):
        return _position_iteration(carry, jrows, errs)

    delta, lam = jax.lax.fori_loop(0, POSITION_ITERATIONS, pos_iter, (tuple(delta), tuple(lam)))
    return _assemble(hx + delta[0], hy + delta[1], ha + delta[2], [th[0] + delta[3], th[1] + delta[4]])


def _sleep(vels, sleep_steps):
    """Sleeping (island = hull + legs); returns (consecutive slow steps, asleep)."""
    slow = jnp.bool_(True)
    for b in range(3):
        vx, vy, w = vels[b]
        slow = slow & (vx * vx + vy * vy <= LINEAR_SLEEP_TOL**2) & (w * w <= ANGULAR_SLEEP_TOL**2)
    sleep_steps = jnp.where(slow, sleep_steps + 1, 0).astype(jnp.int32)
    return sleep_steps, sleep_steps >= SLEEP_STEPS


def _pack_state(s, poses, vels, jimps, cimps, limit_state, leg_contact, sleep_steps, asleep):
    """The new state from the step's scalars; sleeping bodies get zero velocities."""
    f32 = jnp.float32
    awake = (~asleep).astype(f32)
    pos = jnp.stack([jnp.stack([p[0], p[1]]) for p in poses]).astype(f32)
    angle = jnp.stack([p[2] for p in poses]).astype(f32)
    vel = jnp.stack([jnp.stack([v[0], v[1]]) for v in vels]).astype(f32) * awake
    omega = jnp.stack([v[2] for v in vels]).astype(f32) * awake
    joint_impulse = jnp.stack([jnp.stack([jnp.asarray(x, f32) for x in j[:3]]) for j in jimps]).astype(f32)
    motor_impulse = jnp.stack([j[3] for j in jimps]).astype(f32)
    contact_impulse = jnp.stack([jnp.stack([jnp.stack(c[0]), jnp.stack(c[1])], axis=-1) for c in cimps]).astype(f32)
    return s.replace(
        pos=pos,
        angle=angle,
        vel=vel,
        omega=omega,
        joint_impulse=joint_impulse,
        motor_impulse=motor_impulse,
        limit_state=jnp.stack(limit_state),
        contact_impulse=contact_impulse,
        leg_contact=leg_contact,
        sleep_steps=sleep_steps,
    )


def _world_step(s: LunarLanderState, gravity):
    """One Box2D-style `world.Step(1/50)`; returns (new state, hull touched ground, asleep)."""
    bodies = _unpack_bodies(s)
    cons, hull_hit, leg_contact = _collide(bodies, s.ground_y)
    bodies = _integrate_velocities(bodies, gravity)
    limit_state, geo = _joint_geometry(bodies)
    vels, jimps, cimps, extra = _solve_velocities(bodies, geo, cons, limit_state, s)
    hx, hy, ha, th = _integrate_positions(bodies, extra["q"])
    poses = _correct_positions(hx, hy, ha, th, limit_state, cons, extra)
    sleep_steps, asleep = _sleep(vels, s.sleep_steps)
    s = _pack_state(s, poses, vels, jimps, cimps, limit_state, leg_contact, sleep_steps, asleep)
    return s, hull_hit, asleep


def _hull_origin(s: LunarLanderState):
    ox, oy = _rot(s.angle[0], tuple(HULL_CENTER.tolist()))
    return s.pos[0, 0] - ox, s.pos[0, 1] - oy


def _observe(s: LunarLanderState):
    px, py = _hull_origin(s)
    return jnp.stack(
        [
            (px - W / 2) / (W / 2),
            (py - (HELIPAD_Y + LEG_DOWN)) / (H / 2),
            s.vel[0, 0] * (W / 2) / FPS,
            s.vel[0, 1] * (H / 2) / FPS,
            s.angle[0],
            20.0 * s.omega[0] / FPS,
            s.leg_contact[0].astype(jnp.float32),
            s.leg_contact[1].astype(jnp.float32),
        ]
    ).astype(jnp.float32)


def _shaping(obs):
    return (
        -100.0 * jnp.sqrt(obs[0] ** 2 + obs[1] ** 2)
        - 100.0 * jnp.sqrt(obs[2] ** 2 + obs[3] ** 2)
        - 100.0 * jnp.abs(obs[4])
        + 10.0 * obs[6]
        + 10.0 * obs[7]
    )


def _apply_engines(s: LunarLanderState, action, key, params):
    """Velocity change of the hull from the engine impulses; returns (state, m_power, s_power)."""
    disp = jax.random.uniform(key, (2,), jnp.float32, -1.0, 1.0) * (DISPERSION / SCALE)
    a = s.angle[0]
    tip = (jnp.sin(a), jnp.cos(a))
    side = (-tip[1], tip[0])
    px, py = _hull_origin(s)
    main = action == 2
    lateral = (action == 1) | (action == 3)
    direction = (action - 2).astype(jnp.float32)
    # main engine: below the hull, with dispersion
    mox = tip[0] * (MAIN_ENGINE_Y + 2 * disp[0]) + side[0] * disp[1]
    moy = -tip[1] * (MAIN_ENGINE_Y + 2 * disp[0]) - side[1] * disp[1]
    m_pos = (px + mox, py + moy)
    m_imp = (-mox * params.main_engine_power, -moy * params.main_engine_power)
    # side engines (Gymnasium's point uses 17 along the tip and 14 along the up axis)
    lever = 3 * disp[1] + direction * SIDE_ENGINE_AWAY
    sox = tip[0] * disp[0] + side[0] * lever
    soy = -tip[1] * disp[0] - side[1] * lever
    s_pos = (px + sox - tip[0] * SIDE_ENGINE_TIP, py + soy + tip[1] * SIDE_ENGINE_HEIGHT)
    s_imp = (-sox * params.side_engine_power, -soy * params.side_engine_power)
    fm, fs = main.astype(jnp.float32), lateral.astype(jnp.float32)
    ix = fm * m_imp[0] + fs * s_imp[0]
    iy = fm * m_imp[1] + fs * s_imp[1]
    cx, cy = s.pos[0, 0], s.pos[0, 1]
    torque = fm * _cross_vv((m_pos[0] - cx, m_pos[1] - cy), m_imp) + fs * _cross_vv(
        (s_pos[0] - cx, s_pos[1] - cy), s_imp
    )
    vel = s.vel.at[0].add(jnp.stack([ix, iy]) * INV_M[0])
    omega = s.omega.at[0].add(torque * INV_I[0])
    return s.replace(vel=vel, omega=omega), fm, fs


# ------------------------------------------------------------ initial world
def _initial_bodies():
    """Centre-of-mass positions and angles at reset: hull origin at the top centre,
    legs on their hinges at the angles Box2D's first step leaves them."""
    x0, y0 = W / 2, H
    pos, angle = [np.array([x0, y0]) + HULL_CENTER], [0.0]
    for leg in range(2):
        la = LEG_INIT_ANGLES[leg]
        c, s_ = math.cos(la), math.sin(la)
        bx, by = ANCHOR_B[leg]
        pos.append(np.array([x0 - (c * bx - s_ * by), y0 - (s_ * bx + c * by)]))
        angle.append(la)
    return np.stack(pos), np.array(angle)


INIT_POS, INIT_ANGLE = _initial_bodies()
_MASSES = np.array([HULL_MASS, LEG_MASS, LEG_MASS])
SYS_COM = (_MASSES[:, None] * INIT_POS).sum(0) / _MASSES.sum()
SYS_INERTIA = float(
    HULL_INERTIA + 2 * LEG_INERTIA + (_MASSES * ((INIT_POS - SYS_COM) ** 2).sum(1)).sum()
)


def _first_step(push, ground_y, gravity):
    """Gymnasium's reset-time `step(noop)` in closed form.

    At reset the lander is high above the ground and Box2D's first step moves hull
    and legs as one rigid body (the legs get no relative velocity; measured): the reset push (a force on the hull centre integrated over one
    step) becomes linear and angular momentum of the assembly, gravity acts on
    all. This avoids running the full solver inside every auto-reset."""
    r = jnp.asarray((INIT_POS - SYS_COM), jnp.float32)  # [3, 2]
    dv_hull = push * DT * INV_M[0]
    v_sys = dv_hull * (HULL_MASS / _MASSES.sum()) + jnp.array([0.0, DT]) * gravity
    r_h = INIT_POS[0] - SYS_COM
    omega = HULL_MASS * (r_h[0] * dv_hull[1] - r_h[1] * dv_hull[0]) / SYS_INERTIA
    vel = v_sys[None, :] + omega * jnp.stack([-r[:, 1], r[:, 0]], axis=1)
    pos = jnp.asarray(INIT_POS, jnp.float32) + DT * vel
    angle = jnp.asarray(INIT_ANGLE, jnp.float32) + DT * omega
    return LunarLanderState(
        pos=pos.astype(jnp.float32),
        angle=angle.astype(jnp.float32),
        vel=vel.astype(jnp.float32),
        omega=jnp.full((3,), omega, jnp.float32),
        joint_impulse=jnp.zeros((2, 3), jnp.float32),
        motor_impulse=jnp.zeros(2, jnp.float32),
        limit_state=jnp.zeros(2, jnp.int32),
        contact_impulse=jnp.zeros((2, N_FEET, 2), jnp.float32),
        ground_y=ground_y,
        leg_contact=jnp.zeros(2, jnp.bool_),
        sleep_steps=jnp.zeros((), jnp.int32),
        prev_shaping=jnp.zeros((), jnp.float32),
        last_action=jnp.zeros((), jnp.int32),
    )


def _solver_first_step(push, ground_y, gravity):
    """The same first step run through the full solver (used by the tests)."""
    s = _first_step(jnp.zeros(2), ground_y, 0.0)
    s = s.replace(
        pos=jnp.asarray(INIT_POS, jnp.float32),
        angle=jnp.asarray(INIT_ANGLE, jnp.float32),
        vel=jnp.zeros((3, 2), jnp.float32).at[0].set(push * DT * INV_M[0]),
        omega=jnp.zeros(3, jnp.float32),
    )
    return _world_step(s, gravity)[0]


# ------------------------------------------------------------------ the env
class LunarLander(Environment):
    """Gymnasium's LunarLander-v3 with discrete actions (noop, left, main, right)."""

    spec = EnvSpec(name="lunar_lander", obs_shape=(8,), num_actions=4, max_episode_steps=1000)

    @property
    def default_params(self) -> LunarLanderParams:
        return LunarLanderParams()

    def reset_env(self, key, params):
        params = self.default_params if params is None else params
        # one draw for terrain heights and the push (auto-reset runs this every step)
        u = jax.random.uniform(key, (CHUNKS + 3,), jnp.float32)
        height = u[: CHUNKS + 1] * (H / 2)
        height = height.at[CHUNKS // 2 - 2 : CHUNKS // 2 + 3].set(HELIPAD_Y)
        # Gymnasium smooths with 0.33 (not 1/3), and index -1 wraps to the last height
        idx = np.arange(CHUNKS)
        ground_y = 0.33 * (height[idx - 1] + height[idx] + height[idx + 1])
        push = (2.0 * u[CHUNKS + 1 :] - 1.0) * params.initial_random
        state = _first_step(push, ground_y.astype(jnp.float32), params.gravity)
        obs = _observe(state)
        # Gymnasium's reset ends with step(noop), which sets the first shaping value
        return obs, state.replace(prev_shaping=_shaping(obs))

    def _dynamics(self, key, state, action, params):
        params = self.default_params if params is None else params
        action = jnp.asarray(action, jnp.int32)
        state, m_power, s_power = _apply_engines(state, action, key, params)
        state, hull_hit, asleep = _world_step(state, params.gravity)
        state = state.replace(last_action=action)
        obs = _observe(state)
        crashed = hull_hit | (jnp.abs(obs[0]) >= 1.0)
        # the barrier keeps the base class's auto-reset selects from re-fusing the solver
        return _barrier((obs, state, m_power, s_power, crashed, asleep))

    def step_env(self, key, env_state, action, params):
        obs, state, m_power, s_power, crashed, asleep = self._dynamics(key, env_state, action, params)
        shaping = _shaping(obs)
        reward = shaping - env_state.prev_shaping - 0.3 * m_power - 0.03 * s_power
        reward = jnp.where(crashed, -100.0, reward)
        reward = jnp.where(asleep, 100.0, reward)
        state = state.replace(prev_shaping=shaping)
        return obs, state, reward.astype(jnp.float32), crashed | asleep

    def render(self, state, params=None) -> np.ndarray:
        from possjax.envs.render import render_lunar_lander

        s = jax.device_get(state.env_state if hasattr(state, "env_state") else state)
        return render_lunar_lander(
            ground_y=np.asarray(s.ground_y),
            pos=np.asarray(s.pos),
            angle=np.asarray(s.angle),
            action=int(s.last_action),
        )


TERMINAL_REWARDS = ("rest", "awake")


class SparseLunarLander(LunarLander):
    """The thesis's sparse reward: distance/speed penalty each step, +-1 at termination.

    `terminal_reward`: "rest", +1 if the lander came to rest and -1 otherwise (the prose); "awake", +1 if
    it is still awake (crashed or out of bounds) and -1 at rest (what the thesis's code computes).
    """

    spec = EnvSpec(name="sparse_lunar_lander", obs_shape=(8,), num_actions=4, max_episode_steps=1000)

    def __init__(self, terminal_reward: str = "rest"):
        if terminal_reward not in TERMINAL_REWARDS:
            raise ValueError(f"env.terminal_reward must be one of {', '.join(TERMINAL_REWARDS)}, got {terminal_reward!r}.")
        self.rest_reward = 1.0 if terminal_reward == "rest" else -1.0

    def step_env(self, key, env_state, action, params):
        obs, state, _, _, crashed, asleep = self._dynamics(key, env_state, action, params)
        reward = -0.04 * jnp.sqrt(obs[0] ** 2 + obs[1] ** 2) - 0.02 * (jnp.abs(obs[2]) + jnp.abs(obs[3]))
        terminated = crashed | asleep
        reward = jnp.where(terminated, jnp.where(asleep, self.rest_reward, -self.rest_reward), reward)
        return obs, state, reward.astype(jnp.float32), terminated


def make_lunar_lander() -> LunarLander:
    return LunarLander()


def make_sparse_lunar_lander(terminal_reward: str = "rest") -> SparseLunarLander:
    return SparseLunarLander(terminal_reward)


# --------------------------------------------------------- heuristic (jnp)
def heuristic(obs: jax.Array) -> jax.Array:
    """Gymnasium's `heuristic` controller for the discrete lander, in jnp (vmap-able)."""
    s = obs
    angle_targ = jnp.clip(s[0] * 0.5 + s[2] * 1.0, -0.4, 0.4)
    hover_targ = 0.55 * jnp.abs(s[0])
    angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0
    hover_todo = (hover_targ - s[1]) * 0.5 - s[3] * 0.5
    legs = (s[6] != 0) | (s[7] != 0)
    angle_todo = jnp.where(legs, 0.0, angle_todo)
    hover_todo = jnp.where(legs, -s[3] * 0.5, hover_todo)
    a = jnp.where(
        (hover_todo > jnp.abs(angle_todo)) & (hover_todo > 0.05),
        2,
        jnp.where(angle_todo < -0.05, 3, jnp.where(angle_todo > 0.05, 1, 0)),
    )
    return a.astype(jnp.int32)
