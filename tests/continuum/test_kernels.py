"""The numba kernels: analytic Jacobian against finite differences, block-Thomas against LAPACK,
flux conservation."""

from __future__ import annotations

import attrs
import numpy as np
import pytest
import scipy.linalg

import granflow
from granflow.continuum import kernels
from granflow.continuum.solver import ContinuumEngine
from granflow.hooks import MemoryHook
from granflow.laws.drags import Drag


@attrs.frozen
class _CrowdedDrag(Drag):
    """A phi-dependent resistance ``R = R0 (1 - phi)^-2`` (Richardson–Zaki-like)."""

    name = "crowded"
    R0: float = 6.0

    def resistance(self, phi):
        return self.R0 / (1.0 - np.asarray(phi)) ** 2

    def dresistance_dphi(self, phi):
        return 2.0 * self.R0 / (1.0 - np.asarray(phi)) ** 3


def _engine(closure, drag=None, cells=12, kappa=3.0):
    sc = granflow.load_scene(
        "dilation", [f"closure.law={closure}", f"engine.cells={cells}", f"walls.top.kappa={kappa}"]
    )
    if drag is not None:
        sc = attrs.evolve(sc, drag=drag)
    return ContinuumEngine(sc)


def _residual(eng, v, q, psi, c, Pext):
    eng.flux(v, q, Pext)
    F, Fphi, Fdot, FP = eng.closure_terms(v, q, eng.f)
    kernels.assemble_step(
        v, q, psi, c, eng.f, *eng.bands, F, Fphi, Fdot, FP, eng.A, eng.B, eng.C, eng.r
    )
    return eng.r.copy()


def _dense(A, B, C):
    n = B.shape[0]
    J = np.zeros((2 * n, 2 * n))
    for i in range(n):
        J[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = B[i]
        if i > 0:
            J[2 * i : 2 * i + 2, 2 * i - 2 : 2 * i] = A[i]
        if i < n - 1:
            J[2 * i : 2 * i + 2, 2 * i + 2 : 2 * i + 4] = C[i]
    return J


@pytest.mark.parametrize("closure", ["darcy-reynolds", "steady-state"])
@pytest.mark.parametrize("drag", [None, _CrowdedDrag()])
def test_step_jacobian_matches_finite_differences_of_the_residual(closure, drag, rng):
    eng = _engine(closure, drag)
    n = eng.n
    v = 1.0 / (0.7 + 0.05 * rng.random(n))
    q = np.log(20.0 + 40.0 * rng.random(n))
    psi = v * (1 + 1e-3 * rng.standard_normal(n))
    c, Pext = 0.05, 10.0
    r0 = _residual(eng, v, q, psi, c, Pext)
    J = _dense(eng.A, eng.B, eng.C)
    x0 = np.column_stack([v, q]).ravel()
    J_fd = np.zeros_like(J)
    for k in range(2 * n):
        h = 1e-6 * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        rp = _residual(eng, xp[0::2].copy(), xp[1::2].copy(), psi, c, Pext).ravel()
        rm = _residual(eng, xm[0::2].copy(), xm[1::2].copy(), psi, c, Pext).ravel()
        J_fd[:, k] = (rp - rm) / (2 * h)
    assert np.isfinite(r0).all()
    np.testing.assert_allclose(J, J_fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(J)))


def test_block_thomas_solves_like_lapack_banded(rng):
    n = 50
    A = rng.standard_normal((n, 2, 2))
    C = rng.standard_normal((n, 2, 2))
    B = rng.standard_normal((n, 2, 2)) + 6.0 * np.eye(2)
    r = rng.standard_normal((n, 2))
    x = np.zeros((n, 2))
    assert kernels.block_thomas(A, B, C, r, x)
    ab = kernels.blocks_to_banded(A, B, C)
    ref = scipy.linalg.solve_banded((3, 3), ab, r.ravel())
    np.testing.assert_allclose(x.ravel(), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_dense(A, B, C) @ x.ravel(), r.ravel(), atol=1e-12)


def test_flux_divergence_sums_to_the_top_wall_velocity(rng):
    n = 30
    v = 1.0 / (0.6 + 0.1 * rng.random(n))
    q = np.log(1.0 + 100.0 * rng.random(n))
    m = 1.0 / (6.0 + rng.random(n))
    f = np.zeros(n)
    bands = [np.zeros(n) for _ in range(6)]
    dz = 0.3
    ut = kernels.flux_divergence(v, q, m, np.zeros(n), dz, 7.0, 2.0, f, *bands)
    assert np.sum(f) * dz == pytest.approx(ut, rel=1e-13)


def test_a_phi_dependent_drag_runs_and_slows_the_dilation():
    base = granflow.load_scene("dilation", ["engine.cells=40", "protocol.strain=5"])
    stokes, crowded = MemoryHook(), MemoryHook()
    ContinuumEngine(base).run(stokes)
    ContinuumEngine(attrs.evolve(base, drag=_CrowdedDrag())).run(crowded)
    # more resistance to the fluid flow: the layer dilates more slowly
    assert crowded.series["H_over_a"][-1] < stokes.series["H_over_a"][-1]
    assert np.max(np.abs(crowded.series["H_over_a"] / crowded.series["H_wall_over_a"] - 1)) < 1e-12
