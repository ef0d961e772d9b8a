"""The compiled-kernel interface of the laws (what the continuum engine's numba loop calls).

A law may carry a **kernel**: a module-level ``@numba.njit(cache=True)`` function
``kernel(p, c)`` over all the cells of the continuum grid at once, where ``p`` is the law's
parameters, read by name (``p.gamma0``), the fields of a ``typing.NamedTuple`` of floats
(:meth:`granflow.laws.base.Law.kernel_parameters`), and ``c`` the :class:`Cells` below (its
input arrays are read, its output arrays written; the kernel returns nothing). The engine's one
step loop calls it through a first-class function pointer once per Newton iteration, so a
plugin's kernel runs exactly as fast as a built-in's and is compiled and cached in the plugin's
own file. The parameters reach the kernel as one float array with the field names attached at
compile time (:mod:`granflow.laws.parameters`), so every kernel has the same type at the
pointer and the loop is compiled once for all laws.

What each kind of law reads and writes (arrays of the cells, engine units):

- rheology: reads ``q = ln P`` and ``P``; writes ``phi_ss = phi_SS(1/P)`` and
  ``dphi_ss_dlogP = d phi_SS(1/P) / d ln P``;
- closure: reads ``phi``, ``phidot`` (material rate), ``P``, ``phi_ss``, ``dphi_ss_dlogP``
  (the rheology's, already evaluated) and the scalar ``phi_c``; writes ``F`` and its partials
  ``F_phi``, ``F_phidot``, ``F_P``;
- drag: reads ``phi``; writes ``R`` and ``dR_dphi``.

A law without a kernel (``kernel = None``, the default) runs on the documented fallback: the
same loop calls back into Python for the law's vectorised methods (several times slower, see
benchmarks/README.md). A subclass that overrides one of the Python methods a kernel mirrors
(:data:`MIRRORED`) without giving a kernel of its own falls back too, so the kernel can never
disagree with the methods the class defines.

Numba is imported only when a kernel is resolved (``granflow show`` and scene loading never
import it); a built-in law names its kernel as ``"module:function"`` for that reason.
"""

from __future__ import annotations

import importlib
from typing import NamedTuple

import numpy as np

#: the Python methods a kernel of each kind mirrors
MIRRORED = {
    "rheology": ("phi_ss", "dphi_ss_dJ", "phi_ss_of_P", "dphi_ss_dlogP"),
    "closure": ("residual", "partials"),
    "drag": ("resistance", "dresistance_dphi", "is_constant"),
}


class Cells(NamedTuple):
    """The per-cell arrays a law kernel reads and writes (all ``(N,)`` float64, C-contiguous),
    and the jamming fraction ``phi_c`` of the scene's rheology."""

    phi_c: float
    phi: np.ndarray
    phidot: np.ndarray
    q: np.ndarray
    P: np.ndarray
    phi_ss: np.ndarray
    dphi_ss_dlogP: np.ndarray
    R: np.ndarray
    dR_dphi: np.ndarray
    F: np.ndarray
    F_phi: np.ndarray
    F_phidot: np.ndarray
    F_P: np.ndarray

    @classmethod
    def empty(cls, n: int, phi_c: float) -> Cells:
        """Zeroed cells (``n`` of them); ``q`` and ``P`` may be replaced by the caller's."""
        return cls(float(phi_c), *(np.zeros(n) for _ in range(len(cls._fields) - 1)))


def _resolve(ref):
    if isinstance(ref, str):
        module, _, name = ref.partition(":")
        return getattr(importlib.import_module(module), name)
    return ref


def kernel_of(law, kind: str):
    """The compiled kernel of ``law`` (a numba dispatcher), or None when it has none or when
    a subclass overrides a mirrored Python method below the class that gave the kernel."""
    cls = type(law)
    owner = next((k for k in cls.__mro__ if "kernel" in vars(k)), None)
    if owner is None or vars(owner)["kernel"] is None:
        return None
    below = cls.__mro__[: cls.__mro__.index(owner)]
    for method in MIRRORED[kind]:
        if any(method in vars(k) for k in below):
            return None
    return _resolve(vars(owner)["kernel"])


def parameters_of(law) -> tuple:
    """The kernel parameters of ``law`` (:meth:`granflow.laws.base.Law.kernel_parameters`)."""
    return law.kernel_parameters()


def packed_parameters(law, params=None):
    """``law``'s kernel parameters as the step loop passes them: a
    :class:`granflow.laws.parameters.Packed` (the ``Parameters`` class and a float64 array of
    its fields); ``params`` the law's :meth:`~granflow.laws.base.Law.kernel_parameters`
    when the caller has them already. A ``TypeError`` names the law whose parameters are not
    a NamedTuple of floats."""
    from granflow.laws.parameters import pack

    params = parameters_of(law) if params is None else params
    try:
        return pack(params)
    except TypeError as exc:
        raise TypeError(f"{type(law).__name__}.kernel_parameters(): {exc}") from None


def numba_signature(params_cls):
    """The numba signature ``void(ParametersType(params_cls), Cells)`` a kernel is compiled
    for: machine-identical to the step loop's one kernel type ``void(float64[::1], Cells)``
    (:mod:`granflow.laws.parameters`)."""
    from numba import typeof, types

    from granflow.laws.parameters import parameters_type

    return types.void(parameters_type(params_cls), typeof(Cells.empty(1, 1.0)))


def compile_kernel(kernel, params_cls):
    """Compile (or load from its cache) ``kernel`` for parameters of the NamedTuple class
    ``params_cls``; returns the signature."""
    sig = numba_signature(params_cls)
    kernel.compile(sig)
    return sig


def check_kernel(law, rheology=None, rtol: float = 1e-12) -> None:
    """Check a law's compiled kernel against its own Python methods (for plugin tests).

    Evaluates both on states away from the steady state (``phi`` 0.55 to 0.79, ``P`` 1 to
    1e6, rates of both signs) and raises ``AssertionError`` naming the first mismatch.
    ``rheology`` (a closure's; default the power law) must itself have a kernel.
    """
    from granflow.laws.closures import Closure
    from granflow.laws.drags import Drag
    from granflow.laws.rheology import PowerLaw, SteadyRheology

    kind = (
        "closure"
        if isinstance(law, Closure)
        else "drag"
        if isinstance(law, Drag)
        else "rheology"
        if isinstance(law, SteadyRheology)
        else None
    )
    assert kind is not None, f"{law!r} is not a rheology, closure or drag"
    kernel = kernel_of(law, kind)
    assert kernel is not None, f"{type(law).__name__} has no kernel (it runs on the fallback)"
    rheology = PowerLaw() if rheology is None else rheology
    n = 25
    phi = np.linspace(0.55, 0.79, n)
    P = np.logspace(0, 6, n)
    rate = np.linspace(-0.5, 0.5, n)
    c = Cells.empty(n, getattr(rheology, "phi_c", np.inf))
    c.phi[:], c.phidot[:], c.P[:], c.q[:] = phi, rate, P, np.log(P)
    p = packed_parameters(law)  # the compiled code the step loop calls
    if kind == "drag":
        kernel(p, c)
        expect = {"R": law.resistance(phi), "dR_dphi": law.dresistance_dphi(phi)}
    elif kind == "rheology":
        kernel(p, c)
        expect = {"phi_ss": law.phi_ss_of_P(P), "dphi_ss_dlogP": law.dphi_ss_dlogP(P)}
    else:
        rk = kernel_of(rheology, "rheology")
        assert rk is not None, "check_kernel needs a rheology with a kernel"
        rp = packed_parameters(rheology)
        rk(rp, c)
        kernel(p, c)
        F = law.residual(phi, rate, P, rheology)
        Fphi, Fdot, FP = law.partials(phi, rate, P, rheology)
        expect = {"F": F, "F_phi": Fphi, "F_phidot": Fdot, "F_P": FP}
    for name, want in expect.items():
        got = getattr(c, name)
        want = np.broadcast_to(np.asarray(want, dtype=float), got.shape)
        scale = np.maximum(np.abs(want), 1e-300)
        bad = ~(np.abs(got - want) <= rtol * scale + 1e-15)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise AssertionError(
                f"{type(law).__name__} kernel: {name} = {got[i]!r} but the Python method gives "
                f"{want[i]!r} at phi = {phi[i]:.6g}, phidot = {rate[i]:.6g}, P = {P[i]:.6g}"
            )
