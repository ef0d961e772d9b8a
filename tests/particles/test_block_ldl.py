"""The 3x3-block numba ``L D L^T`` of the lubricated solve (:mod:`granflow.particles.
sparse_linalg`): against dense solves, the scalar factorisation, and on indefinite matrices."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from granflow.errors import SolverError
from granflow.particles.direct_solvers import block_ldl_setup, make_direct_solver
from granflow.particles.lubricated_solve import SolveState
from granflow.particles.resistance import LubricatedSystem
from granflow.particles.sparse_linalg import (
    block_ldl_numeric,
    block_ldl_solve,
    block_pattern,
    ldl_symbolic,
    pcg_ldl,
)

sys.path.insert(0, str(Path(__file__).parent))
from test_resistance import packing_problem


def random_block_spd(rng, nb, density, wall):
    """A random SPD matrix of ``nb`` 3x3 blocks with a random block sparsity (``wall``: one
    more unknown coupled to a random subset of the blocks, as the top wall)."""
    n = 3 * nb + (1 if wall else 0)
    g = sp.random(nb, nb, density=density, random_state=rng).toarray() != 0
    mask = np.kron(g | g.T | np.eye(nb, dtype=bool), np.ones((3, 3), dtype=bool))
    full = np.zeros((n, n), dtype=bool)
    full[: 3 * nb, : 3 * nb] = mask
    if wall:
        touch = rng.uniform(size=3 * nb) < 0.2
        full[-1, :-1] = touch
        full[:-1, -1] = touch
        full[-1, -1] = True
    # SPD on that pattern: each entry's own PSD 2x2 piece, plus a positive diagonal
    a = np.diag(rng.uniform(0.1, 2.0, n))
    rows, cols = np.nonzero(np.triu(full, 1))
    for i, j in zip(rows, cols):
        w = abs(rng.normal())
        a[i, i] += w
        a[j, j] += w
        a[i, j] = a[j, i] = w * rng.uniform(-1.0, 1.0)
    return a


def csr(a):
    m = sp.csr_matrix(a)
    m.sort_indices()
    return m.indptr.astype(np.int64), m.indices.astype(np.int32), m.data, m


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    nb=st.integers(1, 30),
    density=st.floats(0.0, 0.3),
    wall=st.booleans(),
)
def test_block_ldl_solves_random_sparse_spd_block_systems_like_a_dense_solve(
    seed, nb, density, wall
):
    rng = np.random.default_rng(seed)
    a = random_block_spd(rng, nb, density, wall)
    n = a.shape[0]
    indptr, indices, data, _ = csr(a)
    d = make_direct_solver("ldl")
    d.new_pattern(indptr, indices, n)
    rhs = rng.normal(size=n)
    x = d.factor_solve(data, rhs)
    ref = np.linalg.solve(a, rhs)
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    # the factor-reusing CG on the factorised matrix itself converges at once
    f = d.f
    y = np.zeros(n)
    status, it, res = pcg_ldl(
        indptr, indices, data, rhs, y, f.lp, f.li, f.lx, f.dfac, f.perm, 1e-10, 5
    )
    assert status == 0 and it <= 1 and res <= 1e-9
    if wall:  # the padded wall block is eliminated last
        assert f.perm[-1] == nb


def test_block_pattern_maps_every_entry_of_the_matrix():
    rng = np.random.default_rng(3)
    a = random_block_spd(rng, 12, 0.2, True)
    n = a.shape[0]
    indptr, indices, data, _ = csr(a)
    bptr, bidx, bslot = block_pattern(n, indptr, indices)
    nb = bptr.shape[0] - 1
    back = np.zeros((3 * nb, 3 * nb))
    for bi in range(nb):
        assert bi in bidx[bptr[bi] : bptr[bi + 1]]  # the diagonal block is always there
        for p in range(bptr[bi], bptr[bi + 1]):
            for e in range(9):
                if bslot[p, e] >= 0:
                    back[3 * bi + e // 3, 3 * bidx[p] + e % 3] = data[bslot[p, e]]
    np.testing.assert_array_equal(back[:n, :n], a)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("where", ["first", "middle", "wall"])
def test_block_ldl_reports_a_matrix_that_is_not_positive_definite(seed, where):
    rng = np.random.default_rng(seed)
    a = random_block_spd(rng, 10, 0.2, True)
    n = a.shape[0]
    k = {"first": 0, "middle": 3 * 5 + 1, "wall": n - 1}[where]
    a[k, k] = -abs(a[k, k])  # one negative diagonal entry: not positive definite
    indptr, indices, data, _ = csr(a)
    assert np.linalg.eigvalsh(a).min() < 0
    d = make_direct_solver("ldl")
    d.new_pattern(indptr, indices, n)
    with pytest.raises(SolverError, match="not positive definite"):
        d.factor(data)
    data = data.copy()
    data[0] = np.nan  # nor a non-finite one
    f = block_ldl_setup(indptr, indices, n)
    nb = f.perm.shape[0]
    args = (f.bptr, f.bidx, f.bslot, data, f.perm, f.iperm, f.lp, f.parent, f.li, f.lx, f.dfac)
    assert block_ldl_numeric(n, *args) < nb


def engine_system(seed):
    """test_resistance's dense600 matrix (gaps down to 1e-8, overlaps of 2 % of the diameter)."""
    pos, rad, nm, ts, width, pairs, kw = packing_problem(600, 0.78, seed, tiny_gaps=5,
                                                         big_overlap=True)  # fmt: skip
    s = LubricatedSystem(nm, ts, len(rad), method="superlu")
    s.assemble(pos, rad, pairs, width, **kw)
    return s


@pytest.mark.parametrize("seed", [11, 12])
def test_block_ldl_agrees_with_the_scalar_one_on_an_engine_matrix(seed):
    s = engine_system(seed)
    n = s.n
    out = {}
    for name in ("ldl", "ldl-scalar"):
        d = make_direct_solver(name)
        d.new_pattern(s.indptr, s.indices, n)
        out[name] = d.factor_solve(s.data, s.rhs)
    xb, xs = out["ldl"], out["ldl-scalar"]
    assert np.linalg.norm(xb - xs) <= 1e-13 * np.linalg.norm(xs)
    # largest component 1.3e-14, 1.5e-14 (D's blocks held as explicit inverses: 1.2e-13, 7e-14)
    assert np.abs(xb - xs).max() <= 5e-14 * np.abs(xs).max()
    a = s.matrix()
    assert np.linalg.norm(s.rhs - a @ xb) <= 1e-14 * np.linalg.norm(s.rhs)
    # the block ordering (a disk's three unknowns together, the wall last) fills as the scalar
    f = block_ldl_setup(s.indptr, s.indices, n)
    assert f.perm[-1] == f.perm.shape[0] - 1
    sperm = np.array([3 * k + c for k in f.perm for c in range(3) if 3 * k + c < n])
    siperm = np.empty_like(sperm)
    siperm[sperm] = np.arange(n)
    nnz_block_order = ldl_symbolic(n, s.indptr, s.indices, sperm, siperm)[0][-1]
    scalar = make_direct_solver("ldl-scalar")
    scalar.new_pattern(s.indptr, s.indices, n)
    scalar.factor(s.data)
    assert nnz_block_order <= 1.1 * scalar.lp[-1]
    # and the solve state of the time loop holds that factorisation
    state = LubricatedSystem(s.n_mobile, s.top_start, s.n_total).numba_state(s._pairs)
    x = np.empty(n)
    state.data[:] = s.data
    nb = state.perm.shape[0]
    assert block_ldl_numeric(n, *state[4:7], state.data, *state[7:14]) == nb
    block_ldl_solve(n, state.lp, state.li, state.lx, state.dfac, state.perm, s.rhs, x,
                    np.empty(3 * nb))  # fmt: skip
    np.testing.assert_array_equal(x, xb)


def test_a_checkpoint_keeps_every_field_of_the_solve_state():
    from granflow.particles.solver import WARM_SLOTS

    assert WARM_SLOTS == SolveState._fields


def test_a_pattern_with_a_repeated_entry_is_refused_not_silently_dropped():
    # 2 I with its (0, 0) entry stored as 1 + 1: the block scatter would keep one of the two
    indptr = np.array([0, 2, 3, 4])
    indices = np.array([0, 0, 1, 2])
    with pytest.raises(ValueError, match="repeats an entry"):
        block_ldl_setup(indptr, indices, 3)
