"""Direct sparse solvers of the object layer's lubricated solve (:class:`granflow.particles.
resistance.LubricatedSystem`, ``method = "cholmod" | "ldl" | "superlu" | "cholespy"``).

The time loop uses none of them but :class:`NumbaLDLSolver`'s ordering and symbolic analysis
(:meth:`~granflow.particles.resistance.LubricatedSystem.numba_state`); the others serve the object
layer's ``method`` choice, its tests (``tests/particles/test_resistance.py``) and the solver
comparison of ``benchmarks/lubrication_solver.py``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from granflow.errors import SolverError
from granflow.particles.sparse_linalg import ldl_numeric, ldl_solve, ldl_symbolic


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


class NumbaLDLSolver(_DirectSolver):
    """Sparse ``L D L^T`` in numba (Davis' up-looking LDL): no dependency beyond SciPy.

    The fill-reducing ordering is SuperLU's minimum degree on ``A + A^T`` (computed once per
    pattern, from the first matrix), then the elimination tree; each step is one numerical
    factorisation (:func:`ldl_numeric`), whose kernels can also be called from a numba loop.
    """

    name = "ldl"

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
    """A direct solver by name: ``"cholmod"``, ``"superlu"``, ``"ldl"``, ``"cholespy"``, ``"auto"``.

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
    raise ValueError(f"unknown direct solver {name!r}")
