"""Measurements: layer height, area fraction, particle stresses, profiles.

Conventions (engine units; a 2D stress is a force per length, in ``eta_f gammadot``). For a
contact with branch vector ``r = x_j - x_i`` and force ``F`` on ``j`` by ``i`` (``fpair``):

- depth-averaged particle pressure ``P_p = (1 / (l_x H)) sum r_y F_y`` and shear stress
  ``tau = -(1 / (l_x H)) sum r_y F_x`` (the contact stresslets ``r (x) F``);
- with lubrication, each sphere of a lubricated pair adds its hydrodynamic stresslet
  ``S = -R_SU (U - U_inf) + R_SE : E_inf`` (Jeffrey 1992 leading terms, trace kept, stress sign:
  :func:`granflow.particles.lubrication.lubrication_stresslets`): ``P_p`` gains
  ``-sum S_yy / (l_x H)`` and ``tau`` gains ``sum S_xy / (l_x H)`` (:func:`stresslet_sums`).
  At this order each pair's ``S_i + S_j`` equals the symmetric force dipole of its lubrication
  force ``F^L`` at contact distance, ``-(a_i + a_j) sym(n (x) F^L)`` (computed by
  :func:`dipole_sums` and :func:`contact_distance_forces`): ``P_p`` and ``tau`` are the
  same to round-off, the profiles differ by how the pair's stresslet is split between its two
  spheres;
- method of planes: ``P(y) = (1/l_x) sum F_y`` over the pairs crossing the line ``y``, with
  ``F`` the force on the upper disk by the lower one (contact plus lubrication forces, branch
  between the centres). Summing the force balance of the disks above ``y`` gives the discrete
  balance ``P(y) - P(H^-) = -(1/l_x) sum_{y_i > y} f^D_{y,i}`` (``f^D`` the drag force *on*
  disk ``i``; physics.md writes it for the force on the fluid). The slab average of the planes
  is the virial of the pair forces with centre-to-centre branches: it differs from the
  stresslet ``P_p`` by the lubrication gap term ``sum (a_i + a_j - r) n_y F^L_y`` only;
- slab profiles (particle stresslets): each contact's ``r_y F_y`` is shared by radius,
  ``a_i/(a_i+a_j)`` to ``i``, and binned by the centre of the disk that holds it; each
  lubrication stresslet ``-S_yy`` is binned by the centre of its sphere
  (:func:`slab_stresslets`);
- ``phi(y)``: exact area of every disk (walls included) inside each slab.

At a record the engine (:class:`granflow.particles.solver.Simulation`) takes the contact forces
of its state from :func:`layer_contact_forces` and, with lubrication, the velocities, forces
and stresslets of the lubricated solve from :func:`lubricated_measurement`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def virial_sums(pos, pairs, fpair, width):
    """``(sum r_y F_y, sum r_y F_x)`` over the pair list."""
    syy = 0.0
    syx = 0.0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        ry = pos[j, 1] - pos[i, 1]
        syy += ry * fpair[p, 1]
        syx += ry * fpair[p, 0]
    return syy, syx


@njit(cache=True)
def dipole_sums(pos, radii, pairs, fpair, width):
    """``(sum s n_y F_y, sum s (n_y F_x + n_x F_y) / 2)`` with ``s = a_i + a_j``: the ``yy`` and
    ``yx`` sums of the symmetric force dipoles at contact distance (the pair sums of the
    leading-order lubrication stresslets, :func:`stresslet_sums`, up to sign).

    ``n = r / |r|`` from ``i`` to ``j`` (minimum image in ``x``), ``F`` the force on ``j``.
    ``P_p`` gains ``sum_yy / (l_x H)`` and ``tau`` gains ``-sum_yx / (l_x H)``.
    """
    syy = 0.0
    syx = 0.0
    for p in range(pairs.shape[0]):
        fx = fpair[p, 0]
        fy = fpair[p, 1]
        if fx == 0.0 and fy == 0.0:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        sr = (radii[i] + radii[j]) / math.sqrt(rx * rx + ry * ry)
        syy += sr * ry * fy
        syx += 0.5 * sr * (ry * fx + rx * fy)
    return syy, syx


@njit(cache=True)
def contact_distance_forces(pos, radii, pairs, fpair, width):
    """``fpair * (a_i + a_j) / |r|``: pair forces whose centre-to-centre virial ``r_y F_y`` is
    the ``yy`` force dipole at contact distance (for :func:`slab_stress` stresslet profiles)."""
    out = np.zeros_like(fpair)
    for p in range(pairs.shape[0]):
        if fpair[p, 0] == 0.0 and fpair[p, 1] == 0.0:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        rx = pos[j, 0] - pos[i, 0]
        rx -= width * np.rint(rx / width)
        ry = pos[j, 1] - pos[i, 1]
        sr = (radii[i] + radii[j]) / math.sqrt(rx * rx + ry * ry)
        out[p, 0] = sr * fpair[p, 0]
        out[p, 1] = sr * fpair[p, 1]
    return out


def nonaffine_velocities(pos, u_na, v_y, n_mobile, top_start, shear=1.0, u_top=0.0):
    """``(U'_x, U'_y, Omega'_z)`` of every disk (n, 3), relative to the imposed flow at its centre.

    Mobile disks: ``u_na`` (N, 3) of the lubricated solve; bottom-wall disks at rest, top-wall
    disks moving with ``(u_top, v_y)`` without rotation, minus ``u_inf = (shear y, 0)`` and
    ``Omega_inf = -shear/2`` (as :func:`granflow.particles.resistance.lubrication_pair_forces`).
    """
    n = pos.shape[0]
    vel = np.empty((n, 3))
    vel[:n_mobile] = u_na[:n_mobile]
    vel[n_mobile:, 0] = -shear * pos[n_mobile:, 1]
    vel[top_start:, 0] += u_top
    vel[n_mobile:, 1] = 0.0
    vel[top_start:, 1] = v_y
    vel[n_mobile:, 2] = 0.5 * shear
    return vel


def pair_lubrication_stresslets(
    pos, radii, pairs, width, n_mobile, top_start, u_na, v_y, shear=1.0, u_top=0.0, *,
    delta=None, gap_cutoff=None, continuous=True, contact_lub=-1.0,
):  # fmt: skip
    """Stresslets of every lubricated pair on its two spheres ``(m, 6)`` (engine units).

    ``(S^i_xx, S^i_xy, S^i_yy, S^j_xx, S^j_xy, S^j_yy)`` per pair, for the solved velocities
    ``u_na, v_y`` (:meth:`granflow.particles.resistance.LubricatedSystem.solve`) and the simple
    shear ``E_xy = shear/2``; ``delta, gap_cutoff, continuous, contact_lub`` those of the solve
    (default: the lubrication module's, :func:`granflow.particles.lubrication.
    lubrication_stresslets`; ``contact_lub < 0``: the lubrication frozen at zero gap).
    """
    from granflow.particles.lubrication import DELTA, GAP_CUTOFF, lubrication_stresslets

    delta = DELTA if delta is None else float(delta)
    gap_cutoff = GAP_CUTOFF if gap_cutoff is None else float(gap_cutoff)
    pairs = np.ascontiguousarray(pairs, dtype=np.int64)
    vel = nonaffine_velocities(pos, u_na, v_y, n_mobile, top_start, shear, u_top)
    out = np.zeros((pairs.shape[0], 6))
    lubrication_stresslets(
        np.ascontiguousarray(pos, dtype=float), np.ascontiguousarray(radii, dtype=float),
        pairs, float(width), vel, n_mobile, 0.0, 0.5 * shear, 0.0, delta, gap_cutoff,
        bool(continuous), out, float(contact_lub),
    )  # fmt: skip
    return out


def stresslet_sums(stresslets):
    """``(sum S_yy, sum S_xy)`` over both spheres of every pair: ``P_p`` gains
    ``-sum_yy / (l_x H)`` and ``tau`` gains ``sum_xy / (l_x H)``."""
    syy = float(np.sum(stresslets[:, 2]) + np.sum(stresslets[:, 5]))
    sxy = float(np.sum(stresslets[:, 1]) + np.sum(stresslets[:, 4]))
    return syy, sxy


@njit(cache=True)
def slab_stresslets(pos, pairs, stresslets, width, edges):
    """Slab averages of ``-S_yy``: each sphere's stresslet binned by its centre.

    ``stresslets (m, 6)`` as :func:`pair_lubrication_stresslets`; disks outside the edges go
    to the end slabs (as :func:`slab_stress`). Per unit area of the slab.
    """
    ns = edges.shape[0] - 1
    out = np.zeros(ns)
    for p in range(pairs.shape[0]):
        for who in range(2):
            w = -stresslets[p, 2 + 3 * who]
            if w == 0.0:
                continue
            y = pos[pairs[p, who], 1]
            k = 0
            while k < ns - 1 and y >= edges[k + 1]:
                k += 1
            out[k] += w
    dy = edges[1:] - edges[:-1]
    return out / (width * dy)


@njit(cache=True)
def method_of_planes(pos, pairs, fpair, width, ys):
    """``P(y)`` for each line in ``ys``: vertical force across it on the upper side, per length."""
    out = np.zeros(ys.shape[0])
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        yi = pos[i, 1]
        yj = pos[j, 1]
        if yi == yj:
            continue
        f = fpair[p, 1] if yj > yi else -fpair[p, 1]
        lo = min(yi, yj)
        hi = max(yi, yj)
        for k in range(ys.shape[0]):
            if lo < ys[k] < hi:
                out[k] += f
    return out / width


@njit(cache=True)
def slab_stress(pos, radii, pairs, fpair, width, edges):
    """Slab averages of ``P_p``: ``(stresslet, planes)``.

    ``stresslet``: per-particle stresslets shared by radius, binned by disk centre (disks
    outside the edges go to the end slabs). ``planes``: the exact slab average of the method
    of planes (each contact's ``r_y F_y`` spread uniformly along its branch).
    """
    ns = edges.shape[0] - 1
    sl = np.zeros(ns)
    mp = np.zeros(ns)
    y0 = edges[0]
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        yi = pos[i, 1]
        yj = pos[j, 1]
        w = (yj - yi) * fpair[p, 1]
        if w == 0.0:
            continue
        s = radii[i] + radii[j]
        for who in range(2):
            y = yi if who == 0 else yj
            share = radii[i] / s if who == 0 else radii[j] / s
            k = 0
            while k < ns - 1 and y >= edges[k + 1]:
                k += 1
            if y < y0:
                k = 0
            sl[k] += share * w
        lo = min(yi, yj)
        hi = max(yi, yj)
        per_len = w / (hi - lo)
        for k in range(ns):
            a = max(lo, edges[k])
            b = min(hi, edges[k + 1])
            if b > a:
                mp[k] += per_len * (b - a)
    dy = edges[1:] - edges[:-1]
    return sl / (width * dy), mp / (width * dy)


@njit(cache=True)
def _disk_area_below(t, a):
    """Area of a disk of radius ``a`` below the line at height ``t`` above its centre."""
    if t <= -a:
        return 0.0
    if t >= a:
        return math.pi * a * a
    return t * math.sqrt(a * a - t * t) + a * a * math.asin(t / a) + 0.5 * math.pi * a * a


@njit(cache=True)
def slab_area_fraction(pos, radii, width, edges):
    """``phi`` in each slab: exact disk areas inside ``[edges[k], edges[k+1]]`` over its area."""
    ns = edges.shape[0] - 1
    out = np.zeros(ns)
    for i in range(pos.shape[0]):
        y = pos[i, 1]
        a = radii[i]
        for k in range(ns):
            lo = edges[k] - y
            hi = edges[k + 1] - y
            if hi <= -a or lo >= a:
                continue
            out[k] += _disk_area_below(hi, a) - _disk_area_below(lo, a)
    dy = edges[1:] - edges[:-1]
    return out / (width * dy)


def slab_edges(H: float, width_target: float = 3.0, max_slabs: int | None = None) -> np.ndarray:
    """Slab edges over ``[0, H]``: ``round(H / 3)`` equal slabs (width 2–4 a for ``H >= 2``),
    at most ``max_slabs`` (wider slabs in a layer taller than foreseen)."""
    n = max(1, round(H / width_target))
    if max_slabs is not None:
        n = min(n, max_slabs)
    return np.linspace(0.0, H, n + 1)


def area_fraction(radii, n_mobile, width, H):
    """``phi_mean``: mobile disks plus the halves of the wall disks inside ``[0, H]``."""
    area = math.pi * (np.sum(radii[:n_mobile] ** 2) + 0.5 * np.sum(radii[n_mobile:] ** 2))
    return float(area / (width * H))


def drag_forces(force, pos, c_t, n_mobile, shear=1.0):
    """Drag force on each mobile disk, ``-c_i (U_i - U_inf)``, from its force balance."""
    from granflow.particles.resistance import solve_drag_only

    n = pos.shape[0]
    vel = np.zeros((n, 2))
    om = np.zeros(n)
    torque = np.zeros(n)
    c_r = np.ones(n)
    solve_drag_only(force, torque, pos, c_t, c_r, n_mobile, shear, vel, om)
    rel = vel[:n_mobile].copy()
    rel[:, 0] -= shear * pos[:n_mobile, 1]
    return -c_t[:n_mobile, None] * rel


def contact_pairs(pos, radii, pairs, width) -> np.ndarray:
    """The listed pairs ``(i, j)`` in contact (centre distance below ``a_i + a_j``, periodic
    in x with period ``width``), ``(c, 2)`` int64."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
    d[:, 0] -= width * np.round(d[:, 0] / width)
    touching = np.hypot(d[:, 0], d[:, 1]) < radii[pairs[:, 0]] + radii[pairs[:, 1]]
    return pairs[touching]


def shared_contact_fraction(state_a, state_b) -> float:
    """Fraction of the contacts between mobile disks of state ``b`` (a
    :meth:`~granflow.particles.solver.Simulation.state_dict`) that state ``a`` also has:
    1 for the same state, near the random level once the contact network has rearranged
    (how far apart kept states must be to seed independent realisations)."""

    def mobile_contacts(st):
        n_mobile = int(st["layout"][0])
        c = contact_pairs(
            np.asarray(st["pos"]), np.asarray(st["radii"]), st["pairs"], float(st["width"])
        )
        c = c[c[:, 1] < n_mobile]
        return {(int(i), int(j)) for i, j in np.sort(c, axis=1)}

    ca, cb = mobile_contacts(state_a), mobile_contacts(state_b)
    return len(ca & cb) / max(len(cb), 1)


def state_summary(state, scene=None) -> dict[str, float]:
    """What a continuum model needs of a particle state (a
    :meth:`~granflow.particles.solver.Simulation.state_dict`, e.g. a kept state at the step):
    ``H_over_a``, ``phi`` (:func:`area_fraction`: the mobile disks plus the halves of the wall
    disks, as the series ``phi_mean``), ``n_mobile``, ``width_over_a``,
    ``stiffness`` (``k_n``) and, with ``scene``, ``kappa`` (the top wall's hydraulic
    resistance as the particle engine applies it: ``6 pi sum_wall a_k / l_x`` for ``"auto"``).
    """
    from granflow.particles import stepper

    n_mobile, n_bottom, _ = (int(v) for v in np.asarray(state["layout"]).ravel())
    width = float(state["width"])
    radii = np.asarray(state["radii"], float)
    H = float(stepper.from_array(stepper.WALL_DTYPE, state["wall"]).H)
    out = {
        "H_over_a": H,
        "phi": area_fraction(radii, n_mobile, width, H),
        "n_mobile": float(n_mobile),
        "width_over_a": width,
        "stiffness": float(stepper.from_array(stepper.PARAM_DTYPE, state["prm"]).k_n),
    }
    if scene is not None:
        r_top = radii[n_mobile + n_bottom :]
        out["kappa"] = float(scene.walls.top.particle_kappa(float(r_top.sum()) / width))
    return out


def particle_pressures(pos, radii, pairs, fpair, width, stresslets=None) -> np.ndarray:
    """The pressure of every disk (n,), engine units: minus half the trace of its stresslet
    over its area ``pi a_i^2``.

    Contacts: each pair's virial ``r . F`` (``r = x_j - x_i``, minimum image in x; ``F`` the
    force on ``j``, positive when the disks push apart) shared by radius, ``a_i / (a_i + a_j)``
    to ``i`` (as the slab profiles share ``r_y F_y``), halved (2-D: ``P = -tr(sigma) / 2``).
    With ``stresslets`` (``(m, 6)``, :func:`pair_lubrication_stresslets`) each sphere adds
    ``-(S_xx + S_yy) / 2``. Summed over the disks (times their areas) it is the isotropic
    counterpart of the layer's ``P_p l_x H`` (:meth:`~granflow.particles.solver.Simulation.
    measure` keeps the ``yy`` part).
    """
    n = pos.shape[0]
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    r = pos[j] - pos[i]
    r[:, 0] -= width * np.rint(r[:, 0] / width)
    w = 0.5 * (r[:, 0] * fpair[:, 0] + r[:, 1] * fpair[:, 1])
    s = radii[i] + radii[j]
    acc = np.zeros(n)
    np.add.at(acc, i, w * radii[i] / s)
    np.add.at(acc, j, w * radii[j] / s)
    if stresslets is not None and len(stresslets):
        np.add.at(acc, i, -0.5 * (stresslets[:, 0] + stresslets[:, 2]))
        np.add.at(acc, j, -0.5 * (stresslets[:, 3] + stresslets[:, 5]))
    return acc / (math.pi * radii**2)


# ---------------------------------------------------------------------- at a record


def layer_contact_forces(sim):
    """``(force, torque, fpair)`` of the contacts at the state of ``sim`` (a
    :class:`granflow.particles.solver.Simulation`; its springs untouched)."""
    lay = sim.layout
    n = lay.n_total
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    fpair = np.zeros((sim.pairs.shape[0], 2))
    prm = sim.prm
    sim.pair_forces(
        sim.pos, sim.radii, sim.pairs, sim.xi.copy(), lay.width, prm.k_n, prm.k_t, prm.mu, force,
        torque, fpair,
    )  # fmt: skip
    return force, torque, fpair


def _loop_solve_state(sim):
    """The time loop's lubricated solve state of the present pair list, or a new one
    (:meth:`~granflow.particles.resistance.LubricatedSystem.numba_state`) when the loop holds
    none for it."""
    lub = getattr(sim, "_lubricated", None)
    if lub is not None and lub.state is not None and lub._pairs is sim.pairs:
        return lub.state
    from granflow.particles.resistance import LubricatedSystem

    lay = sim.layout
    return LubricatedSystem(lay.n_mobile, lay.top_start, lay.n_total).numba_state(sim.pairs)


def lubricated_measurement(sim, J_ext: float):
    """The lubricated solve at the state of ``sim`` and what it gives a record:
    ``(f_lub, (u_na, v_y), stresslets)``, the lubrication force on ``j`` of every pair
    ``(m, 2)``, the non-affine velocities ``(N, 3)`` and the wall's, and the pairs'
    hydrodynamic stresslets on their two spheres ``(m, 6)`` (:func:`pair_lubrication_stresslets`).

    The solve is exactly the first stage of the next step (same contact forces, wall load
    ``P_ext l_x`` with ``P_ext = 1/J_ext``, wall drag ``kappa l_x``), the time loop's
    (:func:`~granflow.particles.lubricated_solve.solve_lubricated`) on the pattern and ordering
    of the loop's solve state with a fresh factorisation
    (:func:`~granflow.particles.lubricated_solve.cold_copy`): a cold first stage, which leaves
    the loop's warm state alone. Raises :class:`~granflow.errors.SolverError` when it fails.
    """
    from granflow.errors import SolverError
    from granflow.particles.assembly import lubrication_pair_forces
    from granflow.particles.lubricated_solve import cold_copy, solve_lubricated
    from granflow.particles.step_loop import wall_drag

    lay = sim.layout
    n = lay.n_total
    force, torque, fpair = layer_contact_forces(sim)
    # as the lubricated kernels: a wall without resistance gets a negligible drag
    kappa_lx = float(wall_drag(sim.kappa * lay.width, sim.c_t, lay.n_mobile))
    shift, contact_lub = sim._lubrication_shift(), sim._contact_lub()
    state = cold_copy(_loop_solve_state(sim), shift)
    vel, om = np.zeros((n, 2)), np.zeros(n)
    _, _, status = solve_lubricated(
        force, torque, sim.pos, sim.radii, sim.pairs, lay.width, sim.c_t, sim.c_r, lay.n_mobile,
        lay.top_start, 1.0, sim.H, float(fpair[sim.top_pairs, 1].sum()) - lay.width / J_ext,
        kappa_lx, state, vel, om, contact_lub,
    )  # fmt: skip
    if status != 0:
        raise SolverError(
            "lubricated velocity solve of the measurement failed (resistance matrix not "
            f"positive definite or residual too large) at strain {sim.strain:.6g}"
        )
    x = state.x
    u_na = x[: 3 * lay.n_mobile].reshape(lay.n_mobile, 3).copy()
    v_y = float(x[-1]) if lay.top_start < n else 0.0
    m = sim.pairs.shape[0]
    f_lub, t_lub = np.zeros((m, 2)), np.zeros((m, 2))
    delta, gap_cutoff = float(state.prm.delta), float(state.prm.cutoff)
    lubrication_pair_forces(
        sim.pos, sim.radii, sim.pairs, float(lay.width), lay.n_mobile, lay.top_start, 1.0,
        float(sim.H), u_na, v_y, delta, gap_cutoff, shift, f_lub, t_lub, contact_lub,
    )  # fmt: skip
    stresslets = pair_lubrication_stresslets(
        sim.pos, sim.radii, sim.pairs, lay.width, lay.n_mobile, lay.top_start, u_na, v_y,
        shear=1.0, u_top=sim.H, delta=delta, gap_cutoff=gap_cutoff, continuous=shift,
        contact_lub=contact_lub,
    )  # fmt: skip
    return f_lub, (u_na, v_y), stresslets
