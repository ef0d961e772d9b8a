"""The ``[engine]`` options of the continuum solver."""

from __future__ import annotations

import attrs

from granflow.errors import SceneError
from granflow.laws.base import Law, positive


def _cells(inst, attribute, value):
    if isinstance(value, bool) or not isinstance(value, int) or value < 4:
        raise ValueError(f"an integer number of cells >= 4|{value!r}")


def _optional_positive(inst, attribute, value):
    if value is not None:
        positive(inst, attribute, value)


@attrs.frozen
class ContinuumOptions(Law):
    """Numerical options of the continuum engine.

    Parameters
    ----------
    cells : int
        Finite volumes on the Lagrangian (particle-content) grid.
    rtol, atol : float
        Local error tolerances of the adaptive strain steps (``atol`` on ``1/phi`` and on
        ``ln P``).
    first_step : float
        First strain step after the step in ``J_ext`` (and after every later jump).
    max_step : float or None
        Largest strain step (default: no bound).
    fixed_step : float or None
        Constant strain steps without error control (convergence studies).
    max_newton : int
        Newton iterations per step before the step is cut.
    newton_tol : float
        Newton stops when its update, in the weighted RMS norm of the error control
        (``atol + rtol |y|``), is below this (exact Jacobian: the remaining error is about its
        square).
    max_order : int
        Largest order of the variable-step BDF formulas (1 to 5). The order is selected at
        every step from the local error estimates at the neighbouring orders
        (:func:`granflow.continuum.stepper.next_step`): low after a jump, up to
        ``max_order`` on smooth relaxation. 5 (the default) is the fastest at tolerances
        1e-4 and tighter (benchmarks/README.md); 1 or 2 give an A-stable integrator.
    dense_output : bool
        Fill the series and profile records from the interpolating polynomial of the BDF
        step that crosses them (as scipy's BDF dense output), the pressure solved from the
        closure's constraint at the interpolated state: the records then neither bound nor
        change the steps (records add no steps), and carry the error of the steps the
        error control takes; the steps still land exactly on every jump and kink of
        ``J_ext`` and on the final strain. ``False`` (the default) lands on every record
        strain: the records bound the steps, which makes them more accurate at a given
        ``rtol`` (benchmarks/README.md). With ``fixed_step`` the steps always land on the
        records.
    jit : bool
        Run the scene's laws on their compiled kernels (:mod:`granflow.laws.kernels`; the
        step loop itself is always compiled); ``False`` calls every law's Python methods
        back from the loop, the fallback a law without a kernel takes (same algorithm, the
        same results to round-off, several times slower).
    """

    name = "continuum"

    cells: int = attrs.field(default=200, validator=_cells)
    rtol: float = attrs.field(default=1e-5, validator=positive)
    atol: float = attrs.field(default=1e-7, validator=positive)
    first_step: float = attrs.field(default=1e-6, validator=positive)
    max_step: float | None = attrs.field(default=None, validator=_optional_positive)
    fixed_step: float | None = attrs.field(default=None, validator=_optional_positive)
    max_newton: int = attrs.field(default=8)
    newton_tol: float = attrs.field(default=1e-2, validator=positive)
    max_order: int = attrs.field(default=5)
    dense_output: bool = attrs.field(default=False, validator=attrs.validators.instance_of(bool))
    jit: bool = attrs.field(default=True, validator=attrs.validators.instance_of(bool))

    def validate(self):
        if (
            isinstance(self.max_newton, bool)
            or not isinstance(self.max_newton, int)
            or (self.max_newton < 2)
        ):
            raise SceneError("max_newton", "an integer >= 2", self.max_newton)
        if (
            isinstance(self.max_order, bool)
            or not isinstance(self.max_order, int)
            or not 1 <= self.max_order <= 5
        ):
            raise SceneError("max_order", "an integer from 1 to 5", self.max_order)
