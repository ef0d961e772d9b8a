"""Sparse resistance assembly and solve of the lubricated monolayer (paper appendix A)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit
from scipy.integrate import solve_ivp

from granflow.errors import SolverError
from granflow.particles.assembly import _local_dofs, build_pattern
from granflow.particles.direct_solvers import cholmod_available, make_direct_solver
from granflow.particles.lubricated_solve import solve_lubricated
from granflow.particles.lubrication import (
    DELTA,
    GAP_CUTOFF,
    contact_dashpot,
    pair_resistance,
    pair_strain_force,
)
from granflow.particles.resistance import LubricatedSystem, solve_drag_only

sys.path.insert(0, str(Path(__file__).parent))
from lubrication_packings import dense_packing, pair_list, set_extreme_gaps

PI = math.pi
DIRECT = ["superlu", "ldl"] + (["cholmod"] if cholmod_available() else [])


def packing_problem(n, phi, seed, *, tiny_gaps=0, big_overlap=False):
    rng = np.random.default_rng(seed)
    pos, rad, nm, ts, width, height = dense_packing(n, phi, rng)
    pairs = pair_list(pos, rad, nm, width)
    if tiny_gaps:
        set_extreme_gaps(pos, rad, pairs, nm, width, rng, n_tiny=tiny_gaps)
    if big_overlap:
        for i, j in pairs:
            if j < nm:
                d = pos[j] - pos[i]
                d[0] -= width * np.rint(d[0] / width)
                pos[j] = pos[i] + d * ((rad[i] + rad[j]) * (1 - 0.02) / np.hypot(*d))
                pos[j, 0] %= width
                break
        pairs = pair_list(pos, rad, nm, width)
    kw = dict(
        shear=1.0,
        u_top=height,
        force=rng.normal(scale=30.0, size=(nm, 2)),
        torque=rng.normal(scale=30.0, size=nm),
        wall_force_y=-20.0 * width,
        kappa_lx=6 * PI * (len(rad) - ts),
    )
    return pos, rad, nm, ts, width, pairs, kw


def solved(method, prob, **opts):
    pos, rad, nm, ts, width, pairs, kw = prob
    s = LubricatedSystem(nm, ts, len(rad), method=method, **opts)
    s.assemble(pos, rad, pairs, width, **kw)
    u, vy = s.solve()
    return s, u, vy


@pytest.fixture(scope="module")
def dense600():
    return packing_problem(600, 0.78, 11, tiny_gaps=5, big_overlap=True)


# --- two-body checks -----------------------------------------------------------------------


@pytest.mark.parametrize("a2", [1.0, 1.4])
def test_two_spheres_pushed_together_close_the_gap_as_the_integrated_lubrication_law(a2):
    a1, force = 1.0, 10.0
    s = LubricatedSystem(2, 2, 2, method=DIRECT[-1])
    radii = np.array([a1, a2])
    pairs = np.array([[0, 1]])

    def rhs(t, x):
        pos = np.array([[x[0], 0.0], [x[1], 0.0]])
        s.assemble(pos, radii, pairs, 1e3, shear=0.0, force=np.array([[force, 0], [-force, 0]]))
        u, _ = s.solve()
        return [u[0, 0], u[1, 0]]

    xi0 = 0.4
    c = a1 + a2
    x0 = [0.0, c * (1 + xi0 / 2)]
    d1, d2 = 6 * PI * a1, 6 * PI * a2
    mu = d1 * d2 / (d1 + d2)
    kap = 12 * PI * a1**2 * a2**2 / c**3
    cut = 1 / (GAP_CUTOFF + DELTA)

    def t_of(xi):  # integral of dt = -(c / 2F) (mu + kap (1/(xi+delta) - cut)) dxi
        xc = max(xi, 0.0)
        t = (mu - kap * cut) * (xi0 - xc) + kap * math.log((xi0 + DELTA) / (xc + DELTA))
        if xi < 0:  # in contact: frozen at zero gap (the dashpot)
            t += (mu + kap * (1 / DELTA - cut)) * (-xi)
        return c / (2 * force) * t

    targets = np.array([0.3, 0.1, 1e-2, 1e-3, 1e-4, 0.0, -5e-3])
    times = [t_of(x) for x in targets]
    sol = solve_ivp(rhs, (0, times[-1]), x0, t_eval=times, rtol=1e-11, atol=1e-13)
    xi = 2 * (sol.y[1] - sol.y[0]) / c - 2
    np.testing.assert_allclose(xi, targets, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("a2", [1.0, 1.4])
def test_a_contact_spring_relaxes_on_the_dashpot_time_not_the_drag_time(a2):
    # overlap delta pushed apart by k_n delta: d(delta)/dt = -k_n delta / (mu + X^A(0))
    a1, k_n, ov0 = 1.0, 1e3, 0.02
    c = a1 + a2
    s = LubricatedSystem(2, 2, 2, method=DIRECT[-1])
    radii = np.array([a1, a2])

    def rhs(t, x):
        ov = c - (x[1] - x[0])
        pos = np.array([[x[0], 0.0], [x[1], 0.0]])
        f = k_n * max(ov, 0.0)
        s.assemble(pos, radii, np.array([[0, 1]]), 1e3, shear=0.0,
                   force=np.array([[-f, 0.0], [f, 0.0]]))  # fmt: skip
        u, _ = s.solve()
        return [u[0, 0], u[1, 0]]

    d1, d2 = 6 * PI * a1, 6 * PI * a2
    tau = (d1 * d2 / (d1 + d2) + contact_dashpot(a1, a2)) / k_n
    times = tau * np.array([0.5, 1.0, 2.0])
    sol = solve_ivp(rhs, (0, times[-1]), [0.0, c - ov0], t_eval=times, rtol=1e-10, atol=1e-13)
    ov = c - (sol.y[1] - sol.y[0])
    np.testing.assert_allclose(ov, ov0 * np.exp(-times / tau), rtol=1e-7)
    assert tau > 200 * d1 * d2 / (d1 + d2) / k_n  # far slower than with drag only


def test_two_equal_spheres_sliding_past_feel_the_log_shear_resistance():
    # sphere 1 pulled along the tangent, sphere 2 free: force balance with Y^A, Y^B, Y^C
    a, xi = 1.0, 2e-3
    s = LubricatedSystem(2, 2, 2, method=DIRECT[-1])
    pos = np.array([[0.0, 0.0], [2 * a * (1 + xi / 2), 0.0]])
    s.assemble(
        pos,
        np.array([a, a]),
        np.array([[0, 1]]),
        1e3,
        shear=0.0,
        force=np.array([[0.0, 1.0], [0.0, 0.0]]),
    )
    u, _ = s.solve()
    blk = pair_resistance(a, a, pos[1, 0], 0.0)
    full = blk + np.diag([6 * PI * a, 6 * PI * a, 8 * PI * a**3] * 2)
    expected = np.linalg.solve(full, [0, 1, 0, 0, 0, 0])
    np.testing.assert_allclose(u.ravel(), expected, rtol=1e-12, atol=1e-15)
    log_l = math.log((GAP_CUTOFF + DELTA) / (xi + DELTA))
    assert full[1, 1] - 6 * PI * a == pytest.approx(PI * a * log_l, rel=1e-12)  # (1/6) 6 pi a
    assert u[1, 1] > 0 and u[0, 2] < 0  # the partner is dragged along, sphere 1 rolls back


@pytest.mark.parametrize("theta", [PI / 4, 3 * PI / 4])
@pytest.mark.parametrize("xi", [0.2, 1e-2, 1e-5])
def test_free_pair_on_a_strain_axis_separates_or_approaches_as_the_two_body_squeeze(theta, xi):
    # two equal force-free spheres in simple shear with the line of centres on the extensional
    # (theta = pi/4) or compressional axis: no tangential forcing (t.E.n = 0), so they co-rotate
    # with the fluid and the relative normal velocity is e r - 2 xa c e / (d + 2 xa),
    # e = n.E.n = +-1/2: the lubrication cancels the affine approach as the gap closes.
    a = 1.0
    c = 2 * a
    r = c * (1 + xi / 2)
    n = np.array([math.cos(theta), math.sin(theta)])
    pos = np.array([[10.0, 10.0], [10.0, 10.0] + r * n])
    s = LubricatedSystem(2, 2, 2, method=DIRECT[-1])
    s.assemble(pos, np.array([a, a]), np.array([[0, 1]]), 1e3, shear=1.0)
    u, _ = s.solve()
    v = np.column_stack([u[:, 0] + pos[:, 1], u[:, 1]])  # full velocities
    e = n[0] * n[1]
    xa = 1.5 * PI * (1 / (xi + DELTA) - 1 / (GAP_CUTOFF + DELTA))
    d = 6 * PI * a
    expected = e * r - 2 * xa * c * e / (d + 2 * xa)
    assert (v[1] - v[0]) @ n == pytest.approx(expected, rel=1e-10)
    np.testing.assert_allclose(u[:, 2], 0.0, atol=1e-12)  # omega = -1/2, the fluid's


def test_without_lubricated_pairs_the_solve_is_the_drag_only_fast_path(rng):
    n = 50
    pos = np.column_stack([rng.uniform(0, 100, n), rng.uniform(0, 100, n)])
    radii = rng.uniform(0.8, 1.2, n)
    force, torque = rng.normal(size=(n, 2)), rng.normal(size=n)
    s = LubricatedSystem(n, n, n, method=DIRECT[0])
    s.assemble(pos, radii, np.zeros((0, 2), dtype=np.int64), 100.0, force=force, torque=torque)
    u, _ = s.solve()
    vel, omega = np.empty((n, 2)), np.empty(n)
    solve_drag_only(force, torque, pos, 6 * PI * radii, 8 * PI * radii**3, n, 1.0, vel, omega)
    np.testing.assert_allclose(
        u[:, :2], vel - np.column_stack([pos[:, 1], 0 * pos[:, 1]]), rtol=1e-13, atol=1e-14
    )
    np.testing.assert_allclose(u[:, 2], omega + 0.5, rtol=1e-13, atol=1e-14)


# --- matrix properties ---------------------------------------------------------------------


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10**6), phi=st.floats(0.75, 0.8))
def test_resistance_matrix_of_random_dense_packings_is_symmetric_positive_definite(seed, phi):
    prob = packing_problem(80, phi, seed, tiny_gaps=2)
    pos, rad, nm, ts, width, pairs, kw = prob
    s = LubricatedSystem(nm, ts, len(rad), method="superlu")
    s.assemble(pos, rad, pairs, width, **kw)
    a = s.matrix().toarray()
    assert np.array_equal(a, a.T)
    np.linalg.cholesky(a)  # raises if not positive definite
    ev = np.linalg.eigvalsh(a)
    assert ev[0] > 0 and ev[0] >= 1e-12 * ev[-1]


def hydro_forces(prob, u, vy):
    """Every disk's non-affine velocity and the pair-by-pair hydrodynamic forces on it."""
    pos, rad, nm, ts, width, pairs, kw = prob
    n = len(rad)
    v = np.zeros((n, 3))
    v[:nm] = u
    v[nm:, 0] = -kw["shear"] * pos[nm:, 1]
    v[ts:, 0] += kw["u_top"]
    v[nm:, 2] = 0.5 * kw["shear"]
    v[ts:, 1] = vy
    f = np.zeros((n, 3))
    dissipation = injected_by_flow = 0.0
    for i, j in pairs:
        d = pos[j] - pos[i]
        d[0] -= width * np.rint(d[0] / width)
        blk = pair_resistance(rad[i], rad[j], *d)
        fe = pair_strain_force(rad[i], rad[j], *d, (0.0, 0.5 * kw["shear"], 0.0))
        vp = np.concatenate([v[i], v[j]])
        fp = -blk @ vp + fe
        f[i] += fp[:3]
        f[j] += fp[3:]
        dissipation += vp @ blk @ vp
        injected_by_flow += vp @ fe
    return v, f, dissipation, injected_by_flow


@pytest.mark.parametrize("method", [*DIRECT, "cg"])
def test_power_from_walls_flow_and_forces_equals_drag_lubrication_and_dashpot_dissipation(
    method, dense600
):
    prob = dense600
    _, rad, nm, ts, _, _, kw = prob
    _, u, vy = solved(method, prob)
    v, f, d_lub, p_flow = hydro_forces(prob, u, vy)
    # the engine-side pair forces agree with this pair-by-pair reference
    pos, _, _, _, width, pairs, _ = prob
    s_ = LubricatedSystem(nm, ts, len(rad), method="superlu")
    s_.assemble(pos, rad, pairs, width, **kw)
    fpair, tpair = s_.pair_forces(pos, rad, width, u, vy, shear=kw["shear"], u_top=kw["u_top"])
    f_k = np.zeros_like(f)
    for k in range(2):
        f_k[:, k] = np.bincount(pairs[:, 1], fpair[:, k], len(rad))
        f_k[:, k] -= np.bincount(pairs[:, 0], fpair[:, k], len(rad))
    f_k[:, 2] = np.bincount(pairs[:, 0], tpair[:, 0], len(rad))
    f_k[:, 2] += np.bincount(pairs[:, 1], tpair[:, 1], len(rad))
    np.testing.assert_allclose(f_k, f, rtol=1e-10, atol=1e-10 * np.abs(f).max())
    drag = np.column_stack([6 * PI * rad[:nm]] * 2 + [8 * PI * rad[:nm] ** 3])
    d_drag = np.sum(drag * u * u) + kw["kappa_lx"] * vy**2
    p_forces = np.sum(u[:, :2] * kw["force"]) + np.sum(u[:, 2] * kw["torque"])
    p_forces += vy * kw["wall_force_y"]
    walls = slice(nm, None)
    p_walls = -np.sum(v[walls, 0] * f[walls, 0]) - np.sum(v[walls, 2] * f[walls, 2])
    total = d_lub + d_drag
    assert d_lub > 0 and p_walls > 0
    assert p_walls + p_flow + p_forces == pytest.approx(total, rel=1e-8)
    # every mobile disk and the top wall are force-free
    given = np.column_stack([kw["force"], kw["torque"]])
    np.testing.assert_allclose(f[:nm] - drag * u + given, 0, atol=1e-7 * np.abs(given).max())
    wall_y = f[ts:, 1].sum() + kw["wall_force_y"] - kw["kappa_lx"] * vy
    assert abs(wall_y) <= 1e-7 * abs(kw["wall_force_y"])


def test_direct_and_iterative_solvers_agree_with_gaps_of_1e_8_and_2_percent_overlaps(dense600):
    results = {m: solved(m, dense600) for m in [*DIRECT, "cg"]}
    ref_u, ref_vy = results[DIRECT[0]][1:]
    scale = np.abs(ref_u).max()
    for m, (s, u, vy) in results.items():
        assert s.info.residual < 1e-9, m
        assert np.abs(u - ref_u).max() <= 1e-6 * scale, m
        assert vy == pytest.approx(ref_vy, rel=1e-6, abs=1e-8 * scale), m


@njit
def pattern_by_sorting_keys(n_mobile, top_start, n_total, pairs):
    """Reference pattern: all (row, col) keys, np.unique, searchsorted."""
    has_wall = top_start < n_total
    wall_dof = 3 * n_mobile if has_wall else -1
    n = 3 * n_mobile + (1 if has_wall else 0)
    m = pairs.shape[0]
    keys = np.empty(9 * n_mobile + 36 * m + 1, dtype=np.int64)
    nk = 0
    for i in range(n_mobile):
        for a in range(3):
            for b in range(3):
                keys[nk] = (3 * i + a) * n + 3 * i + b
                nk += 1
    if has_wall:
        keys[nk] = wall_dof * n + wall_dof
        nk += 1
    g = np.empty(6, dtype=np.int64)
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= n_mobile and j >= n_mobile:
            continue
        _local_dofs(i, n_mobile, top_start, wall_dof, g, 0)
        _local_dofs(j, n_mobile, top_start, wall_dof, g, 3)
        for a in range(6):
            if g[a] < 0:
                continue
            for b in range(6):
                if g[b] >= 0:
                    keys[nk] = g[a] * n + g[b]
                    nk += 1
    ukeys = np.unique(keys[:nk])
    nnz = ukeys.shape[0]
    indptr = np.zeros(n + 1, dtype=np.int64)
    indices = np.empty(nnz, dtype=np.int32)
    for k in range(nnz):
        row = ukeys[k] // n
        indices[k] = ukeys[k] - row * n
        indptr[row + 1] += 1
    for r in range(n):
        indptr[r + 1] += indptr[r]
    slots = np.full((m, 36), -1, dtype=np.int64)
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if i >= n_mobile and j >= n_mobile:
            continue
        _local_dofs(i, n_mobile, top_start, wall_dof, g, 0)
        _local_dofs(j, n_mobile, top_start, wall_dof, g, 3)
        for a in range(6):
            if g[a] < 0:
                continue
            for b in range(6):
                if g[b] >= 0:
                    slots[p, 6 * a + b] = np.searchsorted(ukeys, g[a] * n + g[b])
    diag_slots = np.empty((n_mobile, 9), dtype=np.int64)
    for i in range(n_mobile):
        for a in range(3):
            for b in range(3):
                diag_slots[i, 3 * a + b] = np.searchsorted(ukeys, (3 * i + a) * n + 3 * i + b)
    wall_slot = -1
    if has_wall:
        wall_slot = np.searchsorted(ukeys, wall_dof * n + wall_dof)
    return indptr, indices, slots, diag_slots, wall_slot


def test_blockwise_pattern_equals_the_sorted_key_reference_for_any_pair_order(dense600):
    _, rad, nm, ts, _, pairs, _ = dense600
    rng = np.random.default_rng(5)
    shuffled = pairs[rng.permutation(len(pairs))].copy()
    flip = rng.random(len(pairs)) < 0.5
    shuffled[flip] = shuffled[flip][:, ::-1]
    for pl in (pairs, shuffled):
        got = build_pattern(nm, ts, len(rad), pl)
        ref = pattern_by_sorting_keys(nm, ts, len(rad), pl)
        for a, b in zip(got, ref):
            np.testing.assert_array_equal(a, b)
    # and the assembled system does not depend on the order or orientation of the pairs
    pos, _, _, _, width, _, kw = dense600
    systems = [LubricatedSystem(nm, ts, len(rad), method="superlu") for _ in range(2)]
    for sys_, pl in zip(systems, (pairs, shuffled)):
        sys_.assemble(pos, rad, pl, width, **kw)
    a0, a1 = systems[0].matrix(), systems[1].matrix()
    assert abs(a0 - a1).max() <= 1e-12 * abs(a0).max()
    b0 = systems[0].rhs
    np.testing.assert_allclose(systems[1].rhs, b0, rtol=0, atol=1e-12 * np.abs(b0).max())


def test_numba_callable_solve_matches_the_object_solve_and_reuses_its_factor(dense600):
    pos, rad, nm, ts, width, pairs, kw = dense600
    s = LubricatedSystem(nm, ts, len(rad), method=DIRECT[0], reuse_factor=False)
    # a tight CG tolerance (the default 1e-9 leaves velocity errors ~1e-8 of their size)
    state = LubricatedSystem(nm, ts, len(rad), reuse_tol=1e-12, refactor_iterations=12).numba_state(
        pairs
    )
    n = len(rad)
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    rng = np.random.default_rng(4)
    p = pos.copy()
    for step in range(3):
        p[:nm] += rng.normal(scale=1e-5, size=(nm, 2))
        force[:nm] = kw["force"] * (1 + 0.01 * step)
        torque[:nm] = kw["torque"]
        s.assemble(p, rad, pairs, width, **dict(kw, force=force[:nm]))
        u_ref, vy_ref = s.solve()
        vel, omega = np.zeros((n, 2)), np.zeros(n)
        c_t, c_r = 6 * PI * rad[:nm], 8 * PI * rad[:nm] ** 3
        vmax, vy, status = solve_lubricated(
            force, torque, p, rad, pairs, width, c_t, c_r, nm, ts, kw["shear"], kw["u_top"],
            kw["wall_force_y"], kw["kappa_lx"], state, vel, omega,
        )  # fmt: skip
        assert status == 0
        u = np.column_stack([vel[:nm, 0] - p[:nm, 1], vel[:nm, 1], omega[:nm] + 0.5])
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-10 * np.abs(u_ref).max())
        assert vy == pytest.approx(vy_ref, rel=1e-9)
        assert vmax == pytest.approx(np.hypot(u_ref[:, 0], u_ref[:, 1]).max(), rel=1e-9)
    prm = state[-1]
    assert prm.factorisations == 1 and prm.iterations > 0  # factor reused, CG ran
    c_t[0] = -1e3  # not positive definite: a status, no velocities
    _, _, status = solve_lubricated(
        force, torque, p, rad, pairs, width, c_t, c_r, nm, ts, 1.0, kw["u_top"],
        kw["wall_force_y"], kw["kappa_lx"], LubricatedSystem(nm, ts, n).numba_state(pairs),
        vel, omega,
    )  # fmt: skip
    assert status == 1


# --- solver behaviour ----------------------------------------------------------------------


def test_a_pair_listed_twice_is_refused_instead_of_doubling_its_lubrication():
    s = LubricatedSystem(2, 2, 2)
    with pytest.raises(ValueError, match="listed once"):
        s.set_pairs(np.array([[0, 1], [1, 0]]))


def test_pattern_is_rebuilt_only_when_the_pair_list_changes(dense600):
    pos, rad, nm, ts, width, pairs, kw = dense600
    s = LubricatedSystem(nm, ts, len(rad), method=DIRECT[-1])
    s.assemble(pos, rad, pairs, width, **kw)
    indptr = s.indptr
    s.assemble(pos + 1e-4, rad, pairs.copy(), width, **kw)
    assert s.indptr is indptr and s.info.stats["patterns"] == 1
    s.assemble(pos, rad, pairs[:-1], width, **kw)
    assert s.info.stats["patterns"] == 2


def test_stalled_cg_falls_back_to_the_direct_solver(dense600):
    s, u, _ = solved("cg", dense600, cg_maxiter=5)
    _, ref, _ = solved(DIRECT[0], dense600)
    assert s.info.fallback and s.info.method.startswith("cg->")
    assert np.abs(u - ref).max() <= 1e-9 * np.abs(ref).max()


def test_warm_started_cg_needs_fewer_iterations_than_a_cold_start(dense600):
    pos, rad, nm, ts, width, pairs, kw = dense600
    s = LubricatedSystem(nm, ts, len(rad), method="cg")
    s.assemble(pos, rad, pairs, width, **kw)
    s.solve(np.zeros(s.n))
    cold = s.info.iterations
    kw2 = dict(kw, force=kw["force"] * 1.01)
    s.assemble(pos, rad, pairs, width, **kw2)
    s.solve()
    assert s.info.method == "cg" and s.info.iterations < 0.85 * cold


@pytest.mark.parametrize("method", [*DIRECT, "cg"])
def test_a_non_positive_drag_is_refused_with_a_clear_error_not_a_wrong_velocity(method):
    prob = packing_problem(60, 0.78, 3)
    pos, rad, nm, ts, width, pairs, kw = prob
    s = LubricatedSystem(nm, ts, len(rad), method=method)
    drag = 6 * PI * rad[:nm]
    drag[5] = -1e4
    with pytest.raises(SolverError, match="drag coefficients must be positive"):
        s.assemble(pos, rad, pairs, width, drag_t=drag, **kw)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 60), density=st.floats(0.0, 0.3))
def test_numba_ldl_solves_random_sparse_spd_systems_like_a_dense_solve(seed, n, density):
    rng = np.random.default_rng(seed)
    b = sp.random(n, n, density=density, random_state=rng).toarray()
    a = b @ b.T + np.diag(rng.uniform(0.1, 2.0, n))  # SPD with a random sparsity
    m = sp.csr_matrix(a)
    m.sort_indices()
    d = make_direct_solver("ldl")
    d.new_pattern(m.indptr.astype(np.int64), m.indices, n)
    rhs = rng.normal(size=n)
    x = d.factor_solve(m.data, rhs)
    np.testing.assert_allclose(x, np.linalg.solve(a, rhs), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", DIRECT)
def test_direct_solvers_refuse_an_indefinite_matrix(name):
    # a symmetric matrix with one negative pivot (the factorisations must not accept it)
    a = sp.csr_matrix(np.array([[4.0, 1.0, 0.0], [1.0, -3.0, 1.0], [0.0, 1.0, 5.0]]))
    d = make_direct_solver(name)
    d.new_pattern(a.indptr, a.indices, 3)
    with pytest.raises(SolverError, match="not positive definite"):
        d.factor(a.data)


@pytest.mark.parametrize("method", sorted({DIRECT[-1], "ldl"}))
def test_reused_factorisation_tracks_the_direct_solve_and_refactors_when_stale(method, dense600):
    pos, rad, nm, ts, width, pairs, kw = dense600
    rng = np.random.default_rng(8)
    s = LubricatedSystem(nm, ts, len(rad), method=method, reuse_factor=True)
    ref = LubricatedSystem(nm, ts, len(rad), method=DIRECT[0], reuse_factor=False)
    p = pos.copy()
    for step in range(8):
        p[:nm] += rng.normal(scale=2e-5, size=(nm, 2))  # gaps change step to step
        f = kw["force"] * (1 + 0.01 * step)
        for sys_ in (s, ref):
            sys_.assemble(p, rad, pairs, width, **dict(kw, force=f))
        u, vy = s.solve()
        u_ref, vy_ref = ref.solve()
        # to the CG's relative residual (1e-9 by default), as the direct solve's own check
        tol = 10 * s.reuse_tol
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=tol * np.abs(u_ref).max())
        assert vy == pytest.approx(vy_ref, rel=tol, abs=1e-12)
    assert s.info.stats["factorisations"] <= 4  # the factor was reused ...
    assert s.info.method.endswith("+stale-pcg")
    p[:nm] += rng.normal(scale=3e-2, size=(nm, 2))  # ... until the matrix changed a lot
    s.assemble(p, rad, pairs, width, **kw)
    before = s.info.stats["factorisations"]
    s.solve()
    assert s.info.stats["factorisations"] == before + 1


def test_a_non_finite_position_is_refused_with_a_clear_error():
    pos, rad, nm, ts, width, pairs, kw = packing_problem(60, 0.78, 4)
    pos[3, 1] = np.nan
    s = LubricatedSystem(nm, ts, len(rad), method="cg")
    s.assemble(pos, rad, pairs, width, **kw)
    with pytest.raises(SolverError, match="non-finite"):
        s.solve()


def test_free_top_wall_without_lubricated_neighbours_moves_under_its_load_over_its_drag():
    pos = np.array([[0.0, 5.0], [0.0, 0.0], [0.0, 20.0]])
    s = LubricatedSystem(1, 2, 3, method=DIRECT[0])
    s.assemble(
        pos,
        np.ones(3),
        np.array([[0, 1], [0, 2]]),
        50.0,
        u_top=20.0,
        wall_force_y=-7.0,
        kappa_lx=3.5,
    )
    u, vy = s.solve()
    assert vy == pytest.approx(-2.0, rel=1e-14)
    np.testing.assert_allclose(u, 0.0, atol=1e-15)


@pytest.mark.slow
def test_large_dense_layers_stay_spd_and_solve(full_checks):
    n = 5000 if full_checks else 1500
    prob = packing_problem(n, 0.8, 7, tiny_gaps=20, big_overlap=True)
    for method in [DIRECT[-1], "cg"]:
        s, u, _ = solved(method, prob)
        assert np.all(np.isfinite(u)) and s.info.residual < 1e-9
    assert s.info.method == "cg"
