"""The one time-step loop of the particle engine, generic over the step's velocity solve.

Every kernel (drag only :mod:`~granflow.particles.stepper`, lubricated Heun
:mod:`~granflow.particles.stepper_lubricated`, implicit springs
:mod:`~granflow.particles.stepper_implicit`) runs :func:`run_steps`: per step from
``(x, xi, H)``

1. ``first``: contact forces and the velocity solve at the state, the step ``dt`` (the
   scheme's policy: contact-time bound ``prm.dt_c``, displacement limit, top wall) and the top
   wall's vertical velocity ``v_y``;
2. the tangential-spring rates, an Euler predictor of the mobile disks, the springs and the
   wall (:func:`predictor`);
3. ``second``: forces and velocities at the predicted state;
4. the spring rates there, then ``correct`` (the scheme's correction of the second stage's
   velocities: nothing for Heun, ROS2's third stage with implicit springs);
5. the trapezoidal corrector (:func:`corrector`), the strain counter, the pair-list and
   overlap tests.

A scheme is three njit functions and its own data ``aux`` (a tuple: the solve states of the
lubricated kernels, nothing with drag only):

- ``first(pair_forces, s, aux, H0, remaining, worst, out) -> (ok, dt, last, vy0, Fw, worst)``
  fills ``s.vel0, s.om0`` (and the wall fields of ``out``);
- ``second(pair_forces, s, aux, H1, dt, worst) -> (ok, vy1, worst)`` fills ``s.vel1, s.om1``;
- ``correct(spring_rates, s, aux, dt, vy0, vy1) -> (ok, vy1)`` may change ``s.vel1, s.om1,
  s.rate1`` (:func:`no_correction` for Heun);

``ok`` False: a failed solve (the call stops with :data:`STATUS_SOLVE_FAILED`). The loop is
inlined into each cached entry point (one per scheme and contact law), the scheme resolved at
compile time, so a call costs what a hand-written loop would. (Not inlined, the dispatchers
handed to it would be passed as Python object addresses, which numba's cache refuses.) numba's
cache checks only the entry point's own file: after editing this module, or a scheme's
stages in another, clear ``granflow/particles/__pycache__/*.nb[ic]``.

The engine's scalars are records (:class:`numpy.record` of a structured dtype, written in
place by the kernels): the parameters ``prm`` (:data:`PARAM_DTYPE`), the wall state ``wall``
(:data:`WALL_DTYPE`) and the report ``out`` (:data:`OUT_DTYPE`); :func:`record` makes one.
The arrays of the loop travel in a :class:`Step` named tuple and the parameters in
:class:`Parameters` (floats, by value), read from ``prm`` once per call.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

#: the top wall and the pair-list tracking, updated by the kernels
WALL_DTYPE = np.dtype(
    [
        ("H", np.float64),  #: wall height
        ("offset", np.float64),  #: x offset of the wall disks (mod l_x)
        ("v_y", np.float64),  #: the last step's mean vertical velocity
        ("F_w", np.float64),  #: the last step's vertical contact force on the wall
        ("strain_since_build", np.float64),  #: strain since the pair-list build
        ("na_y", np.float64),  #: the wall's vertical displacement since the build
    ]
)

#: the kernels' parameters (engine units), set by the engine
PARAM_DTYPE = np.dtype(
    [
        ("width", np.float64),  #: box width l_x
        ("k_n", np.float64),  #: normal spring stiffness
        ("k_t", np.float64),  #: tangential spring stiffness
        ("mu", np.float64),  #: Coulomb coefficient mu_p
        ("P_ext", np.float64),  #: imposed wall pressure
        ("kappa", np.float64),  #: the top wall's drag per length
        ("dmax", np.float64),  #: displacement limit per step
        ("dt_c", np.float64),  #: contact-time bound of the step
        ("shear", np.float64),  #: shear rate (1 sheared, 0 during the compression)
        ("skin", np.float64),  #: pair-list skin beyond ``reach``
        ("reach", np.float64),  #: centre distance of the pairs the list must hold
        ("abort", np.float64),  #: overlap at which a call stops (the caller stiffens the springs)
    ]
)

#: what a kernel call reports (and the strain counter it advances)
OUT_DTYPE = np.dtype(
    [
        ("strain", np.float64),  #: strain (time) of the phase
        ("steps", np.int64),  #: steps taken (summed over calls)
        ("overlap", np.float64),  #: largest overlap of the call
        ("dt", np.float64),  #: the last full step
        ("status", np.int64),  #: why the call returned (``STATUS_*``)
        ("capped", np.int64),  #: steps whose wall displacement was capped
        ("F_w", np.float64),  #: the wall's contact force, stiffness and rate terms of the
        ("K_w", np.float64),  #: last step's first stage (``K_w, G``: drag only)
        ("G", np.float64),
        ("v_y", np.float64),  #: the wall velocity of the last step's first stage
        ("retries", np.int64),  #: stage-1 solves repeated on a shorter step (implicit springs)
    ]
)

#: positions of the fields in the flat float arrays of a kept state (``state_dict``'s
#: ``wall``, ``prm`` and ``out``), which are the fields in order (:func:`to_array`)
W_H, W_OFFSET, W_VY, W_FW, W_STRAIN_SINCE_BUILD, W_NA_Y = range(6)
WALL_STATE_SIZE = len(WALL_DTYPE.names)
(
    P_WIDTH,
    P_KN,
    P_KT,
    P_MU,
    P_PEXT,
    P_KAPPA,
    P_DMAX,
    P_DTC,
    P_SHEAR,
    P_SKIN,
    P_REACH,
    P_ABORT,
) = range(12)
PARAM_SIZE = len(PARAM_DTYPE.names)
(
    O_STRAIN,
    O_STEPS,
    O_OVERLAP,
    O_DT,
    O_STATUS,
    O_CAPPED,
    O_FW,
    O_KW,
    O_G,
    O_VY,
    O_RETRIES,
) = range(11)
OUT_SIZE = len(OUT_DTYPE.names)


def record(dtype, **fields):
    """A zeroed record of ``dtype`` with ``fields`` set: a :class:`numpy.record` viewing a
    one-element array (fields as attributes; the kernels take it and write it in place)."""
    rec = np.zeros(1, dtype).view(np.recarray)[0]
    for name, value in fields.items():
        rec[name] = value
    return rec


def to_array(rec) -> np.ndarray:
    """The fields of a record as a flat float array, in order (a kept state's layout)."""
    return np.array([float(v) for v in rec.tolist()], dtype=float)


def from_array(dtype, values):
    """A record of ``dtype`` from :func:`to_array`'s flat array."""
    values = np.asarray(values, dtype=float).ravel()
    rec = record(dtype)
    for k, name in enumerate(dtype.names):
        rec[name] = values[k]
    return rec


STATUS_GOAL, STATUS_REBUILD, STATUS_MAX_STEPS, STATUS_OVERLAP = 0, 1, 2, 3
#: ``out.status`` when a lubricated solve failed (matrix not SPD, residual too large)
STATUS_SOLVE_FAILED = 4

#: relative size of the drag given to a top wall that has none (``kappa = 0``): with
#: lubrication it keeps the system definite when the wall has no lubricated neighbour
FREE_WALL_DRAG = 1e-12


class Parameters(NamedTuple):
    """The kernels' parameters (engine units), read once per call from the ``prm`` record."""

    width: float  #: box width l_x
    k_n: float  #: normal spring stiffness
    k_t: float  #: tangential spring stiffness
    mu: float  #: Coulomb coefficient mu_p
    P_lx: float  #: imposed wall load P_ext l_x
    kappa_lx: float  #: the top wall's drag kappa l_x
    dmax: float  #: displacement limit per step
    dt_c: float  #: contact-time bound of the step
    shear: float  #: shear rate (1 sheared, 0 during the compression)
    skin: float  #: pair-list skin beyond ``reach``
    reach: float  #: centre distance of the interactions the pair list must hold
    abort: float  #: overlap at which the call stops (the caller stiffens the springs)


class Layer(NamedTuple):
    """The layer a kernel call advances: its state arrays (``pos, xi, na`` updated in place)
    and its layout (the engine's :class:`~granflow.particles.packing.Layout`)."""

    pos: np.ndarray  #: (n, 2) positions: the mobile disks, the bottom wall, the top wall
    radii: np.ndarray
    c_t: np.ndarray  #: translational drag coefficients of the mobile disks
    c_r: np.ndarray  #: rotational drag coefficients
    n_mobile: int
    top_start: int  #: index of the first top-wall disk
    top_base_x: np.ndarray  #: x of the top-wall disks at offset 0
    pairs: np.ndarray  #: (m, 2) the pair list
    top_pairs: np.ndarray  #: indices into ``pairs`` of the mobile-top-wall pairs
    xi: np.ndarray  #: (m, 2) tangential springs
    na: np.ndarray  #: (n, 2) non-affine displacement since the pair-list build


class Step(NamedTuple):
    """The state and work arrays of one call of :func:`run_steps` (the scheme reads them)."""

    pos: np.ndarray  #: (n, 2) positions, updated at the end of each step
    radii: np.ndarray
    c_t: np.ndarray  #: translational drag coefficients
    c_r: np.ndarray  #: rotational drag coefficients
    n_mobile: int
    top_start: int
    pairs: np.ndarray  #: (m, 2) the pair list
    top_pairs: np.ndarray  #: indices into ``pairs`` of the mobile-top-wall pairs
    xi: np.ndarray  #: (m, 2) tangential springs
    pos1: np.ndarray  #: positions of the predicted state
    xi1: np.ndarray  #: springs of the predicted state
    force: np.ndarray
    torque: np.ndarray
    fpair: np.ndarray
    vel0: np.ndarray  #: velocities of the first stage
    om0: np.ndarray
    vel1: np.ndarray  #: velocities of the second stage
    om1: np.ndarray
    rate0: np.ndarray  #: spring rates of the first stage
    rate1: np.ndarray  #: spring rates of the second stage
    par: Parameters


@njit(inline="always")
def parameters(prm):
    """:class:`Parameters` from the engine's ``prm`` record (:data:`PARAM_DTYPE`)."""
    width = prm.width
    return Parameters(
        width, prm.k_n, prm.k_t, prm.mu, prm.P_ext * width, prm.kappa * width, prm.dmax,
        prm.dt_c, prm.shear, prm.skin, prm.reach, prm.abort,
    )  # fmt: skip


@njit(cache=True)
def wall_drag(kappa_lx, c_t, n_mobile):
    """The top wall's drag in the lubricated system: ``kappa l_x``, or for a wall without
    resistance a negligible :data:`FREE_WALL_DRAG` times the mobile disks' drag (its
    displacement per step is then capped at the displacement limit instead)."""
    if kappa_lx <= 0.0:
        return FREE_WALL_DRAG * np.sum(c_t[:n_mobile])
    return kappa_lx


@njit(cache=True)
def set_top_wall(pos, top_start, top_base_x, offset, H, width):
    """Place the top-wall disks at ``x = base + offset (mod l_x)``, ``y = H``."""
    for k in range(top_base_x.shape[0]):
        x = top_base_x[k] + offset
        pos[top_start + k, 0] = x - width * math.floor(x / width)
        pos[top_start + k, 1] = H


@njit(inline="always")
def top_wall_force(fpair, top_pairs):
    """Vertical contact force of the mobile disks on the top wall."""
    fw = 0.0
    for q in range(top_pairs.shape[0]):
        fw += fpair[top_pairs[q], 1]
    return fw


@njit(inline="always")
def set_wall_velocity(vel, top_start, u_x, v_y):
    """The top-wall disks move as one rigid body with ``(u_x, v_y)``."""
    for k in range(top_start, vel.shape[0]):
        vel[k, 0] = u_x
        vel[k, 1] = v_y


@njit(inline="always")
def predictor(pos, xi, vel0, rate0, dt, n_mobile, pos1, xi1):
    """Euler predictor of the mobile disks and the springs into ``pos1, xi1``."""
    for i in range(n_mobile):
        pos1[i, 0] = pos[i, 0] + dt * vel0[i, 0]
        pos1[i, 1] = pos[i, 1] + dt * vel0[i, 1]
    for p in range(xi.shape[0]):
        xi1[p, 0] = xi[p, 0] + dt * rate0[p, 0]
        xi1[p, 1] = xi[p, 1] + dt * rate0[p, 1]


@njit(inline="always")
def corrector(pos, pos1, xi, na, wall, vel0, vel1, rate0, rate1, vy0, vy1, H0, H1, off0, Fw,
              dt, shear, width, n_mobile):  # fmt: skip
    """Trapezoidal corrector of positions (wrapped in x), springs, the non-affine
    displacement ``na`` and the wall state, in place."""
    h = 0.5 * dt
    for i in range(n_mobile):
        y0 = pos[i, 1]
        y1 = pos1[i, 1]
        vx = vel0[i, 0] + vel1[i, 0]
        vy = vel0[i, 1] + vel1[i, 1]
        na[i, 0] += h * (vx - shear * (y0 + y1))
        na[i, 1] += h * vy
        x = pos[i, 0] + h * vx
        pos[i, 0] = x - width * math.floor(x / width)
        pos[i, 1] = y0 + h * vy
    for p in range(xi.shape[0]):
        xi[p, 0] += h * (rate0[p, 0] + rate1[p, 0])
        xi[p, 1] += h * (rate0[p, 1] + rate1[p, 1])
    wall.H = H0 + h * (vy0 + vy1)
    wall.offset = off0 + h * shear * (H0 + H1)
    wall.offset -= width * math.floor(wall.offset / width)
    wall.v_y = 0.5 * (vy0 + vy1)
    wall.F_w = Fw
    wall.na_y += h * (vy0 + vy1)
    wall.strain_since_build += dt * shear


@njit(cache=True)
def _mobile_nonaffine_max(na, n_mobile):
    m = 0.0
    for i in range(n_mobile):
        v = na[i, 0] * na[i, 0] + na[i, 1] * na[i, 1]
        if v > m:
            m = v
    return math.sqrt(m)


@njit(inline="always")
def needs_rebuild(na, n_mobile, wall, reach, skin):
    """Pair-list validity: twice the largest non-affine displacement since the build plus the
    affine shear of the listed pairs must stay within the skin."""
    na_max = max(_mobile_nonaffine_max(na, n_mobile), abs(wall.na_y))
    return 2.0 * na_max + (reach + skin) * wall.strain_since_build > skin


@njit(inline="always")
def no_correction(spring_rates, s, aux, dt, vy0, vy1):
    """``correct`` of the Heun schemes: the second stage's velocities as they are."""
    return True, vy1


@njit(inline="always")
def run_steps(
    first, second, correct, pair_forces, spring_rates, layer, wall, prm, strain_goal, max_steps,
    out, aux,
):  # fmt: skip
    """Steps of the scheme ``first, second, correct`` (module docstring) until
    ``out.strain`` reaches ``strain_goal``, the pair list needs a rebuild, an overlap passes
    ``prm.abort`` (the caller stiffens the springs), a solve fails, or ``max_steps`` steps
    were taken.

    ``layer`` is a :class:`Layer`: its ``pos, xi, na`` and the ``wall`` record are updated in
    place; ``out.strain`` is the strain counter of the caller (advanced here), ``out.status``
    says why the call returned (a failed solve leaves the state at the last completed step).
    Inlined into each entry point (module docstring).
    """
    pos, radii, c_t, c_r, n_mobile, top_start, top_base_x, pairs, top_pairs, xi, na = layer
    n = pos.shape[0]
    m = pairs.shape[0]
    par = parameters(prm)
    width = par.width
    shear = par.shear
    s = Step(
        pos, radii, c_t, c_r, n_mobile, top_start, pairs, top_pairs, xi, pos.copy(), xi.copy(),
        np.zeros((n, 2)), np.zeros(n), np.zeros((m, 2)), np.zeros((n, 2)), np.zeros(n),
        np.zeros((n, 2)), np.zeros(n), np.zeros((m, 2)), np.zeros((m, 2)), par,
    )  # fmt: skip
    worst = out.overlap
    steps = 0
    failed = False
    out.status = STATUS_MAX_STEPS
    while steps < max_steps:
        remaining = strain_goal - out.strain
        if remaining <= 0.0:
            out.status = STATUS_GOAL
            break
        H0 = wall.H
        off0 = wall.offset
        set_top_wall(pos, top_start, top_base_x, off0, H0, width)
        ok, dt, last, vy0, Fw, worst = first(pair_forces, s, aux, H0, remaining, worst,
                                                    out)  # fmt: skip
        if not ok:
            failed = True
            break
        set_wall_velocity(s.vel0, top_start, shear * H0, vy0)
        spring_rates(pos, radii, pairs, s.vel0, s.om0, width, s.rate0)
        predictor(pos, xi, s.vel0, s.rate0, dt, n_mobile, s.pos1, s.xi1)
        H1 = H0 + dt * vy0
        off1 = off0 + dt * shear * H0
        set_top_wall(s.pos1, top_start, top_base_x, off1, H1, width)
        ok, vy1, worst = second(pair_forces, s, aux, H1, dt, worst)
        if not ok:
            failed = True
            break
        set_wall_velocity(s.vel1, top_start, shear * H1, vy1)
        spring_rates(s.pos1, radii, pairs, s.vel1, s.om1, width, s.rate1)
        ok, vy1 = correct(spring_rates, s, aux, dt, vy0, vy1)
        if not ok:
            failed = True
            break
        corrector(pos, s.pos1, xi, na, wall, s.vel0, s.vel1, s.rate0, s.rate1, vy0, vy1, H0, H1,
                  off0, Fw, dt, shear, width, n_mobile)  # fmt: skip
        out.strain = strain_goal if last else out.strain + dt
        if not last:  # the last full step (not one cut short to land on the goal)
            out.dt = dt
        steps += 1
        if needs_rebuild(na, n_mobile, wall, par.reach, par.skin):
            out.status = STATUS_REBUILD
            break
        if worst > par.abort:
            out.status = STATUS_OVERLAP
            break
    if failed:
        out.status = STATUS_SOLVE_FAILED
    set_top_wall(pos, top_start, top_base_x, wall.offset, wall.H, width)
    out.steps += steps
    out.overlap = worst
