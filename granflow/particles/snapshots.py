"""Particle snapshots: every disk's position, radius, velocity and forces at one state.

:func:`particle_snapshot` evaluates them from a :class:`~granflow.particles.solver.Simulation`
with the engine's own routines, without touching its state (a snapshot changes nothing in the
trajectory):

- contact forces and torques: the scene's pair-force kernel (``Simulation.pair_forces``) on a
  copy of the tangential springs, as the first stage of the next step sees them;
- velocities: drag only, the diagonal solve of the step
  (:func:`granflow.particles.resistance.solve_drag_only`: ``U_i = U_inf(y_i) + F_i / c_i``),
  the top wall moving with ``(gammadot H, v_y)`` (``v_y`` of the last step); lubricated, the
  lubricated solve at this configuration
  (:meth:`~granflow.particles.solver.Simulation.lubrication_forces`, which a record and a profile at
  the same state share) and its top-wall velocity;
- lubrication forces (lubricated scenes only): that solve's pair forces, ``+F`` on ``j`` and
  ``-F`` on ``i`` of every pair (the engine's convention), summed per disk.

In the overdamped dynamics every mobile disk is then force-free: contact + lubrication + drag
``-c_i (U_i - U_inf(y_i)) = 0`` (to the solver's tolerance).

Engine units: length ``a``, time ``1/gammadot``, force per unit depth ``eta_f gammadot a``
(:data:`granflow.hooks.SNAPSHOT_FIELDS`). ``pressure_over_Pext`` is each disk's pressure
(:func:`granflow.particles.measure.particle_pressures`) over the imposed ``P_ext = 1/J_ext``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from granflow.particles import measure, stepper
from granflow.particles.resistance import solve_drag_only

#: ``species`` codes (:data:`granflow.hooks.SPECIES`)
SMALL, LARGE, BOTTOM_WALL, TOP_WALL = 0, 1, 2, 3


def species_codes(radii: np.ndarray, layout, radii_pair) -> np.ndarray:
    """``species`` of every disk: small / large mobile disks (a size ratio 1 has only
    small ones), then the bottom-wall and the top-wall disks."""
    out = np.empty(layout.n_total, dtype=np.int8)
    a_s, a_l = min(radii_pair), max(radii_pair)
    r = radii[: layout.n_mobile]
    large = (a_l > a_s) & (np.abs(r - a_l) < np.abs(r - a_s))
    out[: layout.n_mobile] = np.where(large, LARGE, SMALL)
    out[layout.n_mobile : layout.top_start] = BOTTOM_WALL
    out[layout.top_start :] = TOP_WALL
    return out


def particle_snapshot(sim, J_ext: float) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """``(data, meta)`` of the simulation's present state at ``J_ext`` (``P_ext = 1/J_ext``).

    ``data``: the per-particle arrays of :data:`granflow.hooks.SNAPSHOT_FIELDS`
    (``lubrication_force`` only for a lubricated scene); ``meta``: ``strain`` (the phase's),
    ``J_ext``, ``H_over_a``, ``width_over_a``, ``n_mobile``, ``n_bottom``, ``n_top``,
    ``stiffness``, ``lubrication``, ``member``.
    """
    lay = sim.layout
    n, nm, ts = lay.n_total, lay.n_mobile, lay.top_start
    pos = sim.pos.copy()
    radii = sim.radii.copy()
    shear = float(sim.prm[stepper.P_SHEAR])
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    fpair = np.zeros((sim.pairs.shape[0], 2))
    sim.pair_forces(
        pos, radii, sim.pairs, sim.xi.copy(), lay.width, sim.prm[stepper.P_KN],
        sim.prm[stepper.P_KT], sim.prm[stepper.P_MU], force, torque, fpair,
    )  # fmt: skip
    vel = np.zeros((n, 2))
    omega = np.zeros(n)
    data: dict[str, np.ndarray] = {}
    stresslets = None
    if sim.part.lubrication:
        f_lub = sim.lubrication_forces(J_ext)
        u_na, v_y = sim.last_lubricated_solve
        stresslets = sim.last_lubricated_stresslets
        vel[:nm, 0] = u_na[:, 0] + shear * pos[:nm, 1]
        vel[:nm, 1] = u_na[:, 1]
        omega[:nm] = u_na[:, 2] - 0.5 * shear
        lub = np.zeros((n, 2))
        np.add.at(lub, sim.pairs[:, 1], f_lub)
        np.add.at(lub, sim.pairs[:, 0], -f_lub)
        data["lubrication_force"] = lub
    else:
        om = np.zeros(n)
        solve_drag_only(force, torque, pos, sim.c_t, sim.c_r, nm, shear, vel, om)
        omega[:nm] = om[:nm]
        v_y = float(sim.wall[stepper.W_VY])
    vel[ts:, 0] = shear * sim.H  # the top wall: one rigid row, no rotation
    vel[ts:, 1] = v_y
    pressure = measure.particle_pressures(pos, radii, sim.pairs, fpair, lay.width, stresslets)
    data = {
        "position": pos,
        "radius": radii,
        "species": species_codes(radii, lay, sim.scene.suspension.radii),
        "velocity": vel,
        "angular_velocity": omega,
        "contact_force": force,
        **data,
        "pressure_over_Pext": pressure * float(J_ext),
    }
    meta = {
        "strain": sim.strain,
        "J_ext": float(J_ext),
        "H_over_a": sim.H,
        "width_over_a": float(lay.width),
        "n_mobile": int(nm),
        "n_bottom": int(lay.n_bottom),
        "n_top": int(lay.n_top),
        "stiffness": sim.k_n,
        "wall_velocity": float(v_y),
        "lubrication": bool(sim.part.lubrication),
        "member": int(sim.member),
    }
    return data, meta
