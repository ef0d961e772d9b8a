"""Direct sparse solvers of the object layer's lubricated solve (:class:`granflow.particles.
resistance.LubricatedSystem`, ``method = "cholmod" | "ldl" | "superlu" | "cholespy"``).

The time loop uses none of these objects, only the block ``L D L^T``'s symbolic analysis
(:func:`block_ldl_setup`, called by :meth:`~granflow.particles.resistance.LubricatedSystem.
numba_state`) and the numba kernels behind :class:`NumbaLDLSolver`; the others serve the
object layer's ``method`` choice, its tests (``tests/particles/test_resistance.py``) and the
solver comparison of ``benchmarks/lubrication_solver.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from granflow.errors import SolverError
from granflow.particles.sparse_linalg import (
    block_ldl_numeric,
    block_ldl_solve,
    block_pattern,
    ldl_numeric,
    ldl_solve,
    ldl_symbolic,
)


def cholmod_available() -> bool:
    """Whether scikit-sparse's CHOLMOD can be imported here."""
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


def _csc(indptr, indices, data, n):
    # A is symmetric: its CSR arrays are also its CSC arrays.
    return sp.csc_matrix((data, indices, indptr), shape=(n, n))


class _DirectSolver:
    """A direct solver: ``new_pattern`` once per sparsity pattern, ``factor`` once per matrix
    (raises :class:`SolverError` unless the matrix is positive definite), ``solve`` per
    right-hand side with the last factorisation."""

    name = ""

    def new_pattern(self, indptr, indices, n):
        raise NotImplementedError

    def factor(self, data):
        raise NotImplementedError

    def solve(self, rhs):
        raise NotImplementedError

    def factor_solve(self, data, rhs):
        self.factor(data)
        return self.solve(rhs)


class CholmodSolver(_DirectSolver):
    """Sparse Cholesky through CHOLMOD (scikit-sparse): symbolic analysis once per pattern.

    ``mode`` is CHOLMOD's ``"simplicial"`` (no BLAS threads; the default) or
    ``"supernodal"``.
    """

    name = "cholmod"

    def __init__(self, mode: str = "simplicial"):
        from sksparse import cholmod

        self._cholmod = cholmod
        self.mode = mode
        self._factor = None

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self._factor = None

    def factor(self, data):
        a = _csc(self._indptr, self._indices, data, self._n)
        try:
            if self._factor is None:
                self._factor = self._cholmod.analyze(a, mode=self.mode, ordering_method="amd")
            self._factor.cholesky_inplace(a)
        except self._cholmod.CholmodError as exc:
            raise SolverError(f"resistance matrix is not positive definite ({exc})") from exc
        # the simplicial factorisation is L D L^T and accepts indefinite matrices: check D
        if self.mode == "simplicial" and not np.all(self._factor.D() > 0.0):
            raise SolverError("resistance matrix is not positive definite (CHOLMOD pivot <= 0)")

    def solve(self, rhs):
        return self._factor.solve_A(rhs)


class SuperLUSolver(_DirectSolver):
    """SciPy's SuperLU without pivoting on the symmetrically permuted matrix.

    The fill-reducing permutation (SuperLU's ``MMD_AT_PLUS_A``) is computed once per pattern;
    later factorisations run on ``P A P^T`` with the natural order.
    """

    name = "superlu"

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self._perm = None

    def _setup(self, data):
        a = _csc(self._indptr, self._indices, data, self._n)
        lu = spla.splu(
            a,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        perm = lu.perm_c
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        # pattern of P A P^T with the map from its data to A's data
        ones = np.arange(1, data.size + 1, dtype=float)
        marker = _csc(self._indptr, self._indices, ones, self._n)
        b = marker[inv][:, inv].tocsc()
        b.sort_indices()
        self._perm = inv
        self._bmap = b.data.astype(np.int64) - 1
        self._bind, self._bptr = b.indices, b.indptr

    def factor(self, data):
        if self._perm is None:
            self._setup(data)
        b = sp.csc_matrix((data[self._bmap], self._bind, self._bptr), shape=(self._n, self._n))
        try:
            lu = spla.splu(
                b,
                permc_spec="NATURAL",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:
            raise SolverError(f"resistance matrix is singular ({exc})") from exc
        # no pivoting on a symmetric matrix: A = L D L^T with D = diag(U); SPD iff D > 0
        if not np.all(lu.U.diagonal() > 0.0):
            raise SolverError("resistance matrix is not positive definite (SuperLU pivot <= 0)")
        self._lu = lu

    def solve(self, rhs):
        x = np.empty_like(rhs)
        x[self._perm] = self._lu.solve(rhs[self._perm])
        return x


class CholespySolver(_DirectSolver):
    """CHOLMOD bundled in the ``cholespy`` wheel (analysis and factorisation at every step)."""

    name = "cholespy"

    def __init__(self):
        import cholespy

        self._mod = cholespy

    def new_pattern(self, indptr, indices, n):
        self._indptr = indptr.astype(np.int32)
        self._indices = indices.astype(np.int32)
        self._n = n

    def factor(self, data):
        try:
            self._s = self._mod.CholeskySolverD(
                self._n, self._indptr, self._indices, data, self._mod.MatrixType.CSR
            )
        except (RuntimeError, ValueError) as exc:
            raise SolverError(f"resistance matrix is not positive definite ({exc})") from exc

    def solve(self, rhs):
        x = np.zeros_like(rhs)
        self._s.solve(np.ascontiguousarray(rhs), x)
        return x


def block_ordering(bptr, bidx, keep_last):
    """Fill-reducing order of a block graph (:func:`~granflow.particles.sparse_linalg.
    block_pattern`): SuperLU's minimum degree on ``A + A^T`` of a surrogate SPD matrix with the
    graph's pattern, the last block kept last when ``keep_last`` (the top wall: coupled to every
    disk that touches it, it would be eliminated late anyway). Returns ``(perm, iperm)``
    (``perm[k]``: the block eliminated ``k``-th)."""
    nb = bptr.shape[0] - 1
    m = nb - 1 if keep_last else nb
    perm = np.arange(nb, dtype=np.int64)
    if m > 1:
        rows = np.repeat(np.arange(nb), np.diff(bptr))
        keep = (rows < m) & (bidx < m)
        r, c = rows[keep], bidx[keep]
        lengths = np.bincount(r, minlength=m)
        vals = np.where(r == c, lengths[r] + 1.0, -1.0)  # diagonally dominant: SPD
        a = sp.csc_matrix((vals, (r, c)), shape=(m, m))
        lu = spla.splu(
            a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        # SuperLU factorises A[:, q] with q[perm_c] = arange: the k-th eliminated is q[k]
        perm[np.asarray(lu.perm_c)] = np.arange(m)
    iperm = np.empty_like(perm)
    iperm[perm] = np.arange(nb)
    return perm, iperm


class BlockLDL(NamedTuple):
    """The arrays of a 3x3-block ``L D L^T`` (:func:`~granflow.particles.sparse_linalg.
    block_ldl_numeric`) of a pattern: its block graph, ordering, elimination tree and the
    numerical factor (``li, lx, dfac``: rewritten by every factorisation)."""

    bptr: np.ndarray  #: block graph of ``A`` (:func:`block_pattern`)
    bidx: np.ndarray
    bslot: np.ndarray
    perm: np.ndarray  #: block ordering and its inverse
    iperm: np.ndarray
    lp: np.ndarray  #: block column pointers and elimination tree of ``L``
    parent: np.ndarray
    li: np.ndarray  #: block rows, 3x3 blocks of ``L``, the 3x3 ``L D L^T`` of ``D``'s blocks
    lx: np.ndarray
    dfac: np.ndarray


def block_ldl_setup(indptr, indices, n) -> BlockLDL:
    """The symbolic analysis of the block ``L D L^T`` of a symmetric CSR pattern (both
    triangles) of size ``n``: block graph, :func:`block_ordering` (a last partial block, the
    padded top wall, kept last), elimination tree and column counts; the numerical arrays
    allocated. Each entry must be stored once (the block scatter keeps one position per
    entry; a duplicate would be dropped, not summed): a pattern with a repeated column in a row
    is refused with ``ValueError``."""
    indptr, indices = np.asarray(indptr), np.asarray(indices)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    keys = rows.astype(np.int64) * max(n, 1) + indices
    if np.unique(keys).size != keys.size:
        raise ValueError("block L D L^T: the CSR pattern repeats an entry (sum duplicates first)")
    bptr, bidx, bslot = block_pattern(n, indptr, indices)
    nb = bptr.shape[0] - 1
    perm, iperm = block_ordering(bptr, bidx, keep_last=n % 3 != 0)
    lp, parent = ldl_symbolic(nb, bptr, bidx, perm, iperm)
    nnz = int(lp[-1])
    return BlockLDL(
        bptr, bidx, bslot, perm, iperm, lp, parent,
        np.zeros(nnz, dtype=np.int32), np.zeros((nnz, 9)), np.zeros((nb, 6)),
    )  # fmt: skip


class NumbaLDLSolver(_DirectSolver):
    """Sparse ``L D L^T`` on 3x3 blocks in numba (Davis' up-looking LDL, blocked): no dependency
    beyond SciPy.

    The unknowns are taken in consecutive triples (a disk's three; a last partial block padded
    with identity); the ordering is SuperLU's minimum degree on the block graph, once per
    pattern (:func:`block_ldl_setup`); each step is one numerical factorisation
    (:func:`block_ldl_numeric`), whose kernels are also those of the numba time loop.
    """

    name = "ldl"

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self.f = None

    def _setup(self):
        self.f = block_ldl_setup(self._indptr, self._indices, self._n)
        self._work = np.empty(3 * self.f.perm.shape[0])

    def factor(self, data):
        if self.f is None:
            self._setup()
        f = self.f
        k = block_ldl_numeric(
            self._n, f.bptr, f.bidx, f.bslot, data, f.perm, f.iperm, f.lp, f.parent, f.li,
            f.lx, f.dfac,
        )  # fmt: skip
        if k < f.perm.shape[0]:
            raise SolverError(
                f"resistance matrix is not positive definite (LDL block {k}: a pivot <= 0 or "
                "not finite)"
            )

    def solve(self, rhs):
        x = np.empty(self._n)
        f = self.f
        block_ldl_solve(self._n, f.lp, f.li, f.lx, f.dfac, f.perm, rhs, x, self._work)
        return x


class ScalarLDLSolver(_DirectSolver):
    """The scalar numba ``L D L^T`` (Davis' LDL, :func:`ldl_numeric`) with SuperLU's minimum
    degree on ``A + A^T`` of the scalar matrix: the engine's before the block one, kept for the
    comparisons (``make_direct_solver("ldl-scalar")``, ``benchmarks/ldl_kernels.py``)."""

    name = "ldl-scalar"

    def new_pattern(self, indptr, indices, n):
        self._indptr, self._indices, self._n = indptr, indices, n
        self.perm = None

    def _setup(self, data):
        a = _csc(self._indptr, self._indices, data, self._n)
        lu = spla.splu(
            a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        # SuperLU factorises A[:, q] with q[perm_c] = arange: the k-th eliminated is q[k]
        self.iperm = np.ascontiguousarray(lu.perm_c, dtype=np.int64)
        self.perm = np.empty_like(self.iperm)
        self.perm[self.iperm] = np.arange(self._n)
        self.lp, self.parent = ldl_symbolic(
            self._n, self._indptr, self._indices, self.perm, self.iperm
        )
        nnz = int(self.lp[-1])
        self.li = np.empty(nnz, dtype=np.int32)
        self.lx = np.empty(nnz)
        self.d = np.empty(self._n)
        self._work = np.empty(self._n)

    def factor(self, data):
        if self.perm is None:
            self._setup(data)
        k = ldl_numeric(
            self._n,
            self._indptr,
            self._indices,
            data,
            self.perm,
            self.iperm,
            self.lp,
            self.parent,
            self.li,
            self.lx,
            self.d,
        )
        if k < self._n:
            raise SolverError(
                f"resistance matrix is not positive definite (LDL pivot {k} <= 0 or not finite)"
            )

    def solve(self, rhs):
        x = np.empty(self._n)
        ldl_solve(self._n, self.lp, self.li, self.lx, self.d, self.perm, rhs, x, self._work)
        return x


def make_direct_solver(name: str = "auto") -> _DirectSolver:
    """A direct solver by name: ``"cholmod"``, ``"superlu"``, ``"ldl"`` (the numba block
    ``L D L^T``), ``"ldl-scalar"`` (its scalar predecessor), ``"cholespy"``, ``"auto"``.

    ``"auto"`` is CHOLMOD when scikit-sparse is installed, the numba LDL otherwise (no
    dependency; its cost against SuperLU's: ``benchmarks/README.md``).
    """
    if name == "auto":
        name = "cholmod" if cholmod_available() else "ldl"
    if name == "cholmod":
        return CholmodSolver()
    if name == "cholmod-supernodal":
        return CholmodSolver(mode="supernodal")
    if name == "superlu":
        return SuperLUSolver()
    if name == "cholespy":
        return CholespySolver()
    if name == "ldl":
        return NumbaLDLSolver()
    if name == "ldl-scalar":
        return ScalarLDLSolver()
    raise ValueError(f"unknown direct solver {name!r}")
