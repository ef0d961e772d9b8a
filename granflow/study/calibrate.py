"""Calibration: the steady law ``phi_SS(J), mu(J)`` and closure parameters from run stores.

Two fits, one error model (:func:`weighted_fit`):

- **steady** (:func:`fit_steady`): the power law ``phi_SS(J) = phi_c - K J^beta`` and
  ``mu(J) = mu_c + (mu_2 - mu_c)/(1 + J_0/J) + J + 2.5 phi_c sqrt(J)``
  (:class:`granflow.laws.rheology.PowerLaw`), fitted jointly (``phi_c`` is in both) to points
  ``(J, phi, mu)`` from steady run stores (:func:`steady_point`) or a CSV table
  (:func:`read_csv`).
- **closure** (:func:`calibrate_closure`): ``gamma0`` of the Darcy–Reynolds closure (or any
  parameters of any registered closure) from step responses in run stores, particle or
  continuum: each evaluation runs the continuum twin of every run
  (:func:`granflow.study.twin.continuum_scene`) and compares ``P_p(0)/P_ext``, ``H - H_i``
  and the ``P_p(y)/P_ext`` profiles at the recorded strains.

Error model
-----------
Weighted least squares (``scipy.optimize.least_squares``, trust-region reflective) on the
residuals ``(model - data) / sigma``. The covariance is the Gauss–Newton one,
``(J^T J)^-1`` of the weighted Jacobian at the solution (in the fitted coordinates: ``ln x``
for a parameter that must be positive, propagated to ``x`` to first order), multiplied by
``max(1, chi2/dof)``: errors are never made smaller than the data's, and grow with the
misfit when the model or the stated errors do not describe the scatter (the PDG scale
factor). Where the data have no errors (a CSV without error columns, a zero standard
error), a quantity's ``sigma`` is estimated from the scatter about the fit
(``RSS / (n - p)`` of that quantity, iterated to convergence), so its ``chi2/dof`` is 1 by
construction and the errors are those of the scatter. Errors in ``J`` enter as an effective
variance ``sigma^2 + (dy/dJ sigma_J)^2``, re-evaluated at the fitted parameters.

A fit is refused (:class:`CalibrationError`, one line) when its points cannot constrain its
free parameters: a quantity with no more points than its law's free parameters, points at
fewer distinct ``J`` than free parameters, or a weighted Jacobian of numerically deficient
rank at the solution (the parameters named).
"""

from __future__ import annotations

import csv
import difflib
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from granflow.errors import GranflowError, SolverError
from granflow.timeseries import time_average

#: singular values of the weighted Jacobian (columns scaled to unit norm) below this times the
#: largest make the fit rank-deficient: the points do not constrain the parameters
RANK_TOL = 1e-8


class CalibrationError(GranflowError):
    """A calibration cannot be made: its input cannot constrain the free parameters, or the
    input is not what a calibration takes."""


# ----------------------------------------------------------------------------- the fit


@attrs.frozen
class Param:
    """A fitted parameter: its name, whether it is fitted as ``ln x`` (it must be positive),
    and bounds on ``x``."""

    name: str
    log: bool = False
    lo: float = -math.inf
    hi: float = math.inf


@attrs.frozen
class FitResult:
    """The outcome of :func:`weighted_fit`.

    ``parameters`` holds every parameter (fixed ones too), ``errors`` the standard errors
    (0 for fixed ones), ``correlation`` the correlation matrix of the ``free`` ones, in their
    order. ``error_scale`` is ``sqrt(max(1, chi2/dof))``, already applied to ``errors``.
    ``blocks`` gives ``chi2`` and the number of residuals of each quantity.
    """

    parameters: dict[str, float]
    errors: dict[str, float]
    free: tuple[str, ...]
    fixed: tuple[str, ...]
    correlation: np.ndarray
    chi2: float
    dof: int
    n_points: int
    n_residuals: int
    error_scale: float
    blocks: dict[str, tuple[float, int]] = attrs.field(factory=dict)
    notes: tuple[str, ...] = ()
    evaluations: int = 0

    @property
    def chi2_per_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    def to_json(self) -> dict[str, Any]:
        """``{"parameters", "errors", "chi2_per_dof", "n_points", ...}`` in plain JSON."""
        return {
            "parameters": {k: float(v) for k, v in self.parameters.items()},
            "errors": {k: float(v) for k, v in self.errors.items()},
            "chi2_per_dof": _finite_or_none(self.chi2_per_dof),
            "n_points": int(self.n_points),
            "chi2": float(self.chi2),
            "dof": int(self.dof),
            "n_residuals": int(self.n_residuals),
            "error_scale": float(self.error_scale),
            "free": list(self.free),
            "fixed": list(self.fixed),
            "correlation": {
                "names": list(self.free),
                "matrix": [[float(c) for c in row] for row in np.asarray(self.correlation)],
            },
            "blocks": {
                k: {"chi2": float(c), "n_residuals": int(n)} for k, (c, n) in self.blocks.items()
            },
            "notes": list(self.notes),
        }


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


def weighted_fit(
    residuals: Callable[[dict[str, float]], np.ndarray],
    params: Sequence[Param],
    start: Mapping[str, float],
    fixed: Mapping[str, float],
    *,
    n_points: int,
    what: str,
    diff_step: float | None = None,
    tol: float = 1e-12,
    max_nfev: int | None = None,
    blocks: Callable[[np.ndarray], dict[str, tuple[float, int]]] | None = None,
    notes: Sequence[str] = (),
) -> FitResult:
    """Minimise ``sum residuals(values)**2`` over the parameters not in ``fixed``.

    ``residuals`` takes every parameter's value (a dict) and returns the weighted residual
    vector ``(model - data) / sigma``. ``start`` gives the free parameters' starting values.
    See the module docstring for the covariance and the refusals; ``what`` names the fit in
    messages.
    """
    free = [p for p in params if p.name not in fixed]
    if not free:
        raise CalibrationError(f"{what}: every parameter is fixed: nothing to fit")
    names = [p.name for p in free]

    def to_x(p: Param, v: float) -> float:
        if p.log:
            if not v > 0:
                raise CalibrationError(f"{what}: expected {p.name} > 0 to start from, got {v!r}")
            return math.log(v)
        return float(v)

    def values(x) -> dict[str, float]:
        out = {k: float(v) for k, v in fixed.items()}
        for p, xi in zip(free, x):
            out[p.name] = math.exp(xi) if p.log else float(xi)
        return out

    lo = np.array([math.log(p.lo) if p.log and p.lo > 0 else (-np.inf if p.log else p.lo)
                   for p in free])  # fmt: skip
    hi = np.array([math.log(p.hi) if p.log and math.isfinite(p.hi) else (np.inf if p.log else p.hi)
                   for p in free])  # fmt: skip
    x0 = np.array([to_x(p, start[p.name]) for p in free])
    margin = 1e-9 * np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0.0)))
    x0 = np.maximum(x0, np.where(np.isfinite(lo), lo + margin, -np.inf))
    margin = 1e-9 * np.maximum(1.0, np.abs(np.where(np.isfinite(hi), hi, 0.0)))
    x0 = np.minimum(x0, np.where(np.isfinite(hi), hi - margin, np.inf))
    calls = [0]

    def fun(x):
        calls[0] += 1
        r = np.asarray(residuals(values(x)), dtype=float)
        if not np.all(np.isfinite(r)):
            # a trial outside the law's range: a large finite misfit steers the step back
            r = np.where(np.isfinite(r), r, 1e6)
        return r

    r0 = fun(x0)
    n_res = r0.size
    if n_res <= len(free):
        raise CalibrationError(
            f"{what}: expected more points than free parameters ({len(free)}: "
            f"{', '.join(names)}), got {n_res}"
        )
    from scipy.optimize import least_squares

    kwargs: dict[str, Any] = {"method": "trf", "x_scale": "jac"}
    kwargs.update(ftol=tol, xtol=tol, gtol=tol)
    if diff_step is not None:
        kwargs["diff_step"] = diff_step
    if max_nfev is not None:
        kwargs["max_nfev"] = max_nfev
    with np.errstate(all="ignore"):
        res = least_squares(fun, x0, bounds=(lo, hi), **kwargs)
    if res.status < 0:  # pragma: no cover - scipy's own input failures
        raise CalibrationError(f"{what}: the minimisation failed: {res.message}")
    jac = np.asarray(res.jac, dtype=float)
    chi2 = float(np.sum(res.fun**2))
    dof = n_res - len(free)
    cov_x = _covariance(jac, names, what)
    vals = values(res.x)
    scale = math.sqrt(max(1.0, chi2 / dof))
    d = np.array([vals[p.name] if p.log else 1.0 for p in free])
    cov = cov_x * np.outer(d, d)
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(all="ignore"):
        corr = cov / np.outer(err, err)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    errors = {k: 0.0 for k in fixed}
    errors.update({k: float(e * scale) for k, e in zip(names, err)})
    notes = list(notes)
    if res.status == 0:
        notes.append(f"stopped at the limit of {calls[0]} evaluations: may not be converged")
    at_bound = [p.name for p, a in zip(free, res.active_mask) if a != 0]
    if at_bound:
        notes.append(
            f"{', '.join(at_bound)} at the bound of the fitted range: its error is not reliable"
        )
    return FitResult(
        parameters={p.name: vals[p.name] for p in params},
        errors={p.name: errors[p.name] for p in params},
        free=tuple(names),
        fixed=tuple(p.name for p in params if p.name in fixed),
        correlation=corr,
        chi2=chi2,
        dof=dof,
        n_points=int(n_points),
        n_residuals=int(n_res),
        error_scale=scale,
        blocks=blocks(res.fun) if blocks is not None else {},
        notes=tuple(notes),
        evaluations=calls[0],
    )


def _covariance(jac: np.ndarray, names: Sequence[str], what: str) -> np.ndarray:
    """``(J^T J)^-1`` by SVD; refuses a rank-deficient ``J`` naming the unconstrained
    parameters (the largest components of the null directions)."""
    if not np.all(np.isfinite(jac)):
        raise CalibrationError(f"{what}: the Jacobian at the solution is not finite")
    norms = np.linalg.norm(jac, axis=0)
    if np.any(norms == 0.0):
        dead = [n for n, v in zip(names, norms) if v == 0.0]
        raise CalibrationError(
            f"{what}: the points do not depend on {', '.join(dead)}: cannot constrain it "
            "(fix it with --fix NAME=VALUE)"
        )
    _, s, vt = np.linalg.svd(jac / norms, full_matrices=False)
    if s[-1] < RANK_TOL * s[0]:
        bad = sorted({names[int(np.argmax(np.abs(v)))] for v, sv in zip(vt, s)
                      if sv < RANK_TOL * s[0]})  # fmt: skip
        raise CalibrationError(
            f"{what}: the points cannot constrain {', '.join(bad)} (rank-deficient Jacobian, "
            f"condition {s[0] / max(s[-1], 1e-300):.3g}); give points that vary them or fix "
            "them with --fix NAME=VALUE"
        )
    inv = (vt.T / s**2) @ vt
    return inv / np.outer(norms, norms)


def _check_fix(fix: Mapping[str, float], known: Sequence[str], what: str) -> dict[str, float]:
    out = {}
    for k, v in fix.items():
        if k not in known:
            near = difflib.get_close_matches(k, list(known), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise CalibrationError(
                f"{what}: --fix {k}: expected one of {', '.join(known)}, got {k!r}{hint}"
            )
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CalibrationError(f"{what}: --fix {k}: expected a finite number, got {v!r}")
        out[k] = float(v)
    return out


def parse_fix(items: Sequence[str]) -> dict[str, float]:
    """``["K=0.67", ...]`` -> ``{"K": 0.67}``; one-line errors for bad items."""
    out = {}
    for item in items or ():
        name, sep, raw = str(item).partition("=")
        name = name.strip()
        if not sep or not name:
            raise CalibrationError(f"--fix {item!r}: expected NAME=VALUE")
        try:
            value = float(raw)
        except ValueError:
            raise CalibrationError(
                f"--fix {item!r}: expected a number after '=', got {raw.strip()!r}"
            ) from None
        if not math.isfinite(value):
            raise CalibrationError(f"--fix {item!r}: expected a finite number")
        out[name] = value
    return out


# ----------------------------------------------------------------------------- steady law

PHI_PARAMS = ("phi_c", "K", "beta")
MU_PARAMS = ("mu_c", "mu_2", "J_0")
STEADY_PARAMS = (
    Param("phi_c", False, 1e-6, 1.0 - 1e-9),
    Param("K", True, 1e-6, 1e3),
    Param("beta", True, 1e-3, 10.0),
    Param("mu_c", False, 0.0, math.inf),
    Param("mu_2", False, 0.0, math.inf),
    Param("J_0", True, 1e-12, 1e3),
)
STEADY_NAMES = tuple(p.name for p in STEADY_PARAMS)


@attrs.frozen
class SteadyPoint:
    """One steady state: viscous number ``J`` (granflow's: ``eta_f gammadot / P_p``, the
    particle pressure), area fraction ``phi`` and friction ``mu = tau / P_p``, with standard
    errors (NaN: unknown; ``phi`` or ``mu`` NaN: not measured)."""

    J: float
    phi: float
    mu: float
    J_err: float = math.nan
    phi_err: float = math.nan
    mu_err: float = math.nan
    source: str = ""
    notes: tuple[str, ...] = ()


def phi_ss(v: Mapping[str, float], J):
    return v["phi_c"] - v["K"] * np.power(J, v["beta"])


def dphi_ss_dJ(v: Mapping[str, float], J):
    return -v["K"] * v["beta"] * np.power(J, v["beta"] - 1.0)


def mu_of_J(v: Mapping[str, float], J):
    return (
        v["mu_c"]
        + (v["mu_2"] - v["mu_c"]) / (1.0 + v["J_0"] / J)
        + J
        + 2.5 * v["phi_c"] * np.sqrt(J)
    )


def dmu_dJ(v: Mapping[str, float], J):
    return (
        (v["mu_2"] - v["mu_c"]) * v["J_0"] / (J + v["J_0"]) ** 2
        + 1.0
        + 1.25 * v["phi_c"] / np.sqrt(J)
    )


def _known(err) -> np.ndarray:
    err = np.asarray(err, float)
    return np.isfinite(err) & (err > 0)


def _distinct(J) -> int:
    J = np.asarray(J, float)
    return int(np.unique(np.round(np.log(J), 9)).size) if J.size else 0


def _linear_best(trials, design, y, w):
    """The trial (of a nonlinear parameter) whose weighted linear least squares in the
    remaining parameters fits best: ``(trial, {name: coefficient})``.

    ``design(trial) -> (columns, names, target)``."""
    best = None
    for t in trials:
        cols, names, target = design(t)
        if cols:
            A = np.stack(cols, axis=1) * w[:, None]
            coef, *_ = np.linalg.lstsq(A, target * w, rcond=None)
            rss = float(np.sum((A @ coef - target * w) ** 2))
        else:
            coef, rss = np.zeros(0), float(np.sum((target * w) ** 2))
        if best is None or rss < best[0]:
            best = (rss, float(t), dict(zip(names, (float(c) for c in coef))))
    return best[1], best[2]


def _phi_start(J, phi, w, fixed) -> dict[str, float]:
    """Starting ``phi_c, K, beta``: ``beta`` on a grid, ``phi_c, K`` linear."""
    v = {k: fixed[k] for k in PHI_PARAMS if k in fixed}
    if phi.size and len(v) < 3:

        def design(beta):
            cols, names, target = [], [], phi.copy()
            if "phi_c" in fixed:
                target = target - fixed["phi_c"]
            else:
                cols.append(np.ones_like(J))
                names.append("phi_c")
            if "K" in fixed:
                target = target + fixed["K"] * J**beta
            else:
                cols.append(-(J**beta))
                names.append("K")
            return cols, names, target

        betas = [fixed["beta"]] if "beta" in fixed else np.linspace(0.1, 1.5, 57)
        beta, coef = _linear_best(betas, design, phi, w)
        v.setdefault("beta", beta)
        for k, c in coef.items():
            v.setdefault(k, c)
    v.setdefault("phi_c", 0.8)
    v.setdefault("K", 0.5)
    v.setdefault("beta", 0.5)
    if "phi_c" not in fixed:
        v["phi_c"] = float(np.clip(v["phi_c"], 0.05, 0.999))
    if "K" not in fixed:
        v["K"] = max(v["K"], 1e-3)
    return v


def _mu_start(J, mu, w, phi_c, fixed) -> dict[str, float]:
    """Starting ``mu_c, mu_2, J_0``: ``J_0`` on a log grid, ``mu_c, mu_2`` linear."""
    v = {k: fixed[k] for k in MU_PARAMS if k in fixed}
    if mu.size and len(v) < 3:
        base = mu - J - 2.5 * phi_c * np.sqrt(J)

        def design(J0):
            s = 1.0 / (1.0 + J0 / J)
            cols, names, target = [], [], base.copy()
            if "mu_c" in fixed:
                target = target - fixed["mu_c"] * (1 - s)
            else:
                cols.append(1 - s)
                names.append("mu_c")
            if "mu_2" in fixed:
                target = target - fixed["mu_2"] * s
            else:
                cols.append(s)
                names.append("mu_2")
            return cols, names, target

        J0s = [fixed["J_0"]] if "J_0" in fixed else np.logspace(-6, 1, 71)
        J0, coef = _linear_best(J0s, design, mu, w)
        v.setdefault("J_0", J0)
        for k, c in coef.items():
            v.setdefault(k, max(c, 0.0))
    v.setdefault("mu_c", 0.32)
    v.setdefault("mu_2", 0.7)
    v.setdefault("J_0", 0.005)
    return v


def fit_steady(points: Sequence[SteadyPoint], fix: Mapping[str, float] | None = None) -> FitResult:
    """Fit the power-law rheology to ``points`` (see the module docstring); ``fix`` holds
    parameters kept at given values. Returns a :class:`FitResult` whose ``parameters`` are a
    ``[rheology]`` table's (``law = "power-law"`` aside)."""
    what = "calibrate steady"
    fixed = _check_fix(dict(fix or {}), STEADY_NAMES, what)
    pts = list(points)
    if not pts:
        raise CalibrationError(f"{what}: expected steady points (run stores or CSV rows), got none")
    J = np.array([p.J for p in pts], float)
    for p in pts:
        if not (math.isfinite(p.J) and p.J > 0):
            raise CalibrationError(f"{what}: expected J > 0 at every point, got J = {p.J!r}"
                                   f"{' (' + p.source + ')' if p.source else ''}")  # fmt: skip
    phi_all = np.array([p.phi for p in pts], float)
    mu_all = np.array([p.mu for p in pts], float)
    iphi = np.flatnonzero(np.isfinite(phi_all))
    imu = np.flatnonzero(np.isfinite(mu_all))
    free_phi = [n for n in PHI_PARAMS if n not in fixed]
    free_mu = [n for n in MU_PARAMS if n not in fixed]
    for label, idx, free_block in (("phi", iphi, free_phi), ("mu", imu, free_mu)):
        if not free_block:
            continue
        law = "phi_SS(J)" if label == "phi" else "mu(J)"
        if idx.size <= len(free_block):
            raise CalibrationError(
                f"{what}: expected more {label} points than the free parameters of {law} "
                f"({len(free_block)}: {', '.join(free_block)}), got {idx.size}; give more "
                "points or fix parameters with --fix NAME=VALUE"
            )
        d = _distinct(J[idx])
        if d < len(free_block):
            raise CalibrationError(
                f"{what}: the {label} points sit at {d} distinct J; expected at least "
                f"{len(free_block)} to constrain {', '.join(free_block)} of {law} (or fix "
                "some with --fix NAME=VALUE)"
            )
    Jp, phi = J[iphi], phi_all[iphi]
    Jm, mu = J[imu], mu_all[imu]
    sJp = np.array([pts[i].J_err for i in iphi], float)
    sJm = np.array([pts[i].J_err for i in imu], float)
    sJp = np.where(_known(sJp), sJp, 0.0)
    sJm = np.where(_known(sJm), sJm, 0.0)
    sphi = np.array([pts[i].phi_err for i in iphi], float)
    smu = np.array([pts[i].mu_err for i in imu], float)
    notes = []
    scatter = {}
    for label, s, y in (("phi", sphi, phi), ("mu", smu, mu)):
        scatter[label] = bool(y.size) and not np.all(_known(s))
        if scatter[label]:
            notes.append(f"{label}: errors unknown (some or all): sigma estimated from the scatter")
    # the phi_c of the mu law is counted in the phi block (where it is constrained)
    p_phi = len(free_phi)
    p_mu = len(free_mu)
    sig_phi = np.where(_known(sphi), sphi, 1.0) if not scatter["phi"] else np.full(phi.size, 1e-2)
    sig_mu = np.where(_known(smu), smu, 1.0) if not scatter["mu"] else np.full(mu.size, 1e-2)
    v = _phi_start(Jp, phi, 1 / sig_phi, fixed)
    v.update(_mu_start(Jm, mu, 1 / sig_mu, v["phi_c"], fixed))
    result = None
    for _ in range(12):
        eff_phi = np.sqrt(sig_phi**2 + (dphi_ss_dJ(v, Jp) * sJp) ** 2) if phi.size else sig_phi
        eff_mu = np.sqrt(sig_mu**2 + (dmu_dJ(v, Jm) * sJm) ** 2) if mu.size else sig_mu

        def residuals(vals, eff_phi=eff_phi, eff_mu=eff_mu):
            with np.errstate(all="ignore"):
                return np.concatenate(
                    [(phi_ss(vals, Jp) - phi) / eff_phi, (mu_of_J(vals, Jm) - mu) / eff_mu]
                )

        n_phi = phi.size

        def blocks(r, n_phi=n_phi):
            return {
                "phi": (float(np.sum(r[:n_phi] ** 2)), n_phi),
                "mu": (float(np.sum(r[n_phi:] ** 2)), int(r.size - n_phi)),
            }

        result = weighted_fit(
            residuals,
            STEADY_PARAMS,
            {k: v[k] for k in STEADY_NAMES if k not in fixed},
            fixed,
            n_points=len(pts),
            what=what,
            blocks=blocks,
            notes=notes,
        )
        new = dict(result.parameters)
        change = max(abs(new[k] - v[k]) / max(abs(v[k]), 1e-12) for k in STEADY_NAMES)
        v = new
        updated = False
        for label, y, model, dJ, sJ, p in (
            ("phi", phi, phi_ss(v, Jp), dphi_ss_dJ(v, Jp), sJp, p_phi),
            ("mu", mu, mu_of_J(v, Jm), dmu_dJ(v, Jm), sJm, p_mu),
        ):
            if not scatter[label]:
                continue
            dof = max(y.size - p, 1)
            var = float(np.sum((y - model) ** 2)) / dof - float(np.mean((dJ * sJ) ** 2))
            floor = 1e-12 * max(float(np.max(np.abs(y))), 1e-300)
            s = math.sqrt(max(var, floor**2))
            old = sig_phi[0] if label == "phi" else sig_mu[0]
            if abs(s - old) > 1e-6 * old:
                updated = True
            if label == "phi":
                sig_phi = np.full(y.size, s)
            else:
                sig_mu = np.full(y.size, s)
        if not updated and change < 1e-9:
            break
    return result


# ----------------------------------------------------------------------------- steady input

#: the bulk phi is the mean of the profile slabs whose centres lie in this part of [0, H]
BULK_PART = (0.25, 0.75)
#: records needed in the steady window of a run for a time average
MIN_RECORDS = 4


def steady_window(strain, J_ext, from_strain: float | None = None) -> float:
    """The first strain of the steady part of a run's records: ``from_strain`` if given,
    else the middle of the last stretch at constant ``J_ext`` (after the last step or the
    end of the last ramp; the first half of it is the transient)."""
    if from_strain is not None:
        return float(from_strain)
    s = np.asarray(strain, float)
    J = np.asarray(J_ext, float)
    changed = np.flatnonzero(~np.isclose(J, J[-1], rtol=1e-9, atol=0.0))
    s0 = float(s[changed[-1] + 1]) if changed.size else float(s[0])
    return s0 + 0.5 * (float(s[-1]) - s0)


def _bulk_phi(run, start: float) -> tuple[float, float, str]:
    """``(phi, error, note)`` of the bulk: the central slabs of each profile after
    ``start``, time-averaged (Sokal); one profile has no error (NaN); without profiles the
    ``phi_mean`` series (walls included) stands in."""
    prof = run.profiles
    values = []
    if prof and "strain" in prof and np.size(prof["strain"]):
        for k, s in enumerate(np.asarray(prof["strain"], float)):
            if s < start:
                continue
            y = np.asarray(prof["y_over_a"][k], float)
            phi = np.asarray(prof["phi"][k], float)
            ok = np.isfinite(y) & np.isfinite(phi)
            if ok.sum() < 2:
                continue
            y, phi = y[ok], phi[ok]
            H = run.at_strain("H_over_a", float(s))
            if not math.isfinite(H):
                H = float(y.max() + 0.5 * (y.max() - y.min()) / max(y.size - 1, 1))
            mid = (y >= BULK_PART[0] * H) & (y <= BULK_PART[1] * H)
            if mid.any():
                values.append(float(phi[mid].mean()))
    if len(values) >= 2:
        m, e = time_average(values)
        return m, e, ""
    if len(values) == 1:
        return values[0], math.nan, "one profile in the steady window: phi error unknown"
    return math.nan, math.nan, "no profile in the steady window"


def _run_values(run, from_strain: float | None) -> tuple[dict[str, tuple[float, float]], list]:
    """``{"J": (mean, err), "phi": ..., "mu": ...}`` of one (member) run's steady window."""
    name = str(run.path) if run.path is not None else "<memory>"
    s = run.series
    need = ("strain", "J_ext", "Pp_mean_over_Pext", "tau_mean_over_Pext")
    missing = [k for k in need if k not in s]
    if missing:
        raise CalibrationError(
            f"calibrate steady: run {name!r}: expected the series {', '.join(need)}, "
            f"{', '.join(missing)} missing"
        )
    strain = np.asarray(s["strain"], float)
    if strain.size == 0:
        raise CalibrationError(f"calibrate steady: run {name!r} has no records")
    start = steady_window(strain, s["J_ext"], from_strain)
    Pp = np.asarray(s["Pp_mean_over_Pext"], float)
    keep = (strain >= start) & np.isfinite(Pp) & (Pp > 0)
    if keep.sum() < MIN_RECORDS:
        raise CalibrationError(
            f"calibrate steady: run {name!r} has {int(keep.sum())} records after strain "
            f"{start:g}; expected at least {MIN_RECORDS} for a time average (--from-strain)"
        )
    J = np.asarray(s["J_ext"], float)[keep] / Pp[keep]
    mu = np.asarray(s["tau_mean_over_Pext"], float)[keep] / Pp[keep]
    out = {"J": time_average(J), "mu": time_average(mu)}
    phi, phi_err, note = _bulk_phi(run, start)
    notes = [note] if note else []
    if not math.isfinite(phi):
        if "phi_mean" not in s:
            raise CalibrationError(
                f"calibrate steady: run {name!r} has neither profiles nor phi_mean after "
                f"strain {start:g}"
            )
        phi, phi_err = time_average(np.asarray(s["phi_mean"], float)[keep])
        notes.append("phi from the phi_mean series (wall disks' halves counted)")
    out["phi"] = (phi, phi_err)
    out["start"] = (start, 0.0)
    return out, notes


def steady_point(run, from_strain: float | None = None) -> SteadyPoint:
    """The steady state of a run store (path or :class:`~granflow.runs.store.Run`).

    The steady window is :func:`steady_window` (the second half of the last stretch at
    constant ``J_ext``, or from ``from_strain``), each record a sample (the record grid is
    log-spaced: in the second half of a stretch its spacing varies by a factor 2 at most).
    Per record, the particle viscous number ``J = J_ext / (P_p/P_ext)`` (``J = 1/P_p`` in
    engine units) and ``mu = tau / P_p = tau_mean_over_Pext / Pp_mean_over_Pext``, from the
    depth-averaged ``P_p`` and the shear stress on the top wall (fluid included); the bulk
    ``phi`` is the mean of the profile slabs in the central half of the layer (``y`` in
    ``[H/4, 3H/4]``: the layering at the walls and the wall disks left out), one value per
    profile in the window. Each time average has the standard error
    ``s sqrt(2 tau_int / n)`` of :func:`granflow.timeseries.time_average` (Sokal's window).

    A realisations store: each member's averages, combined by their mean with the larger of
    the propagated error and the member-to-member scatter ``std / sqrt(n)``. A zero error (a
    deterministic run) counts as unknown.
    """
    from granflow.study.twin import as_run, run_name

    run = as_run(run)
    members = [m for m in run.members if m.series]
    per = []
    notes: list[str] = []
    for r in members or [run]:
        vals, n = _run_values(r, from_strain)
        per.append(vals)
        notes.extend(x for x in n if x not in notes)
    combined = {}
    for key in ("J", "phi", "mu"):
        means = np.array([p[key][0] for p in per], float)
        errs = np.array([p[key][1] for p in per], float)
        m = float(np.mean(means))
        if len(per) == 1:
            e = float(errs[0])
        else:
            within = float(np.sqrt(np.sum(errs**2)) / len(per)) if np.all(_known(errs)) else 0.0
            between = float(np.std(means, ddof=1) / math.sqrt(len(per)))
            e = max(within, between)
        combined[key] = (m, e if e > 0 else math.nan)
    label = run_name(run) + (f" ({len(members)} members)" if members else "")
    return SteadyPoint(
        J=combined["J"][0],
        phi=combined["phi"][0],
        mu=combined["mu"][0],
        J_err=combined["J"][1],
        phi_err=combined["phi"][1],
        mu_err=combined["mu"][1],
        source=label,
        notes=tuple(notes),
    )


CSV_COLUMNS = ("J", "phi", "mu")
CSV_ERRORS = ("J_err", "phi_err", "mu_err")


def read_csv(path) -> list[SteadyPoint]:
    """Steady points from a CSV table with a header row: columns ``J``, ``phi``, ``mu`` and
    optionally ``J_err``, ``phi_err``, ``mu_err`` (other columns are ignored; lines starting
    with ``#`` are comments; an empty ``phi`` or ``mu`` cell is a quantity not measured).
    ``J`` is granflow's viscous number, ``eta_f gammadot / P_p`` with the particle pressure."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"calibrate steady: {str(p)!r} cannot be read: {exc}") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1)
             if line.strip() and not line.lstrip().startswith("#")]  # fmt: skip
    if not lines:
        raise CalibrationError(f"calibrate steady: {str(p)!r} holds no table")
    rows = list(csv.reader([line for _, line in lines]))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise CalibrationError(
            f"calibrate steady: {str(p)!r}: expected the columns {', '.join(CSV_COLUMNS)} "
            f"(and optionally {', '.join(CSV_ERRORS)}), found {', '.join(header) or 'none'}"
        )
    index = {c: header.index(c) for c in (*CSV_COLUMNS, *CSV_ERRORS) if c in header}
    points = []
    for (lineno, _), row in zip(lines[1:], rows[1:]):
        vals = {}
        for c, i in index.items():
            cell = row[i].strip() if i < len(row) else ""
            if cell == "" and c != "J":
                vals[c] = math.nan
                continue
            try:
                vals[c] = float(cell)
            except ValueError:
                raise CalibrationError(
                    f"calibrate steady: {str(p)!r} line {lineno}, column {c}: expected a "
                    f"number, got {cell!r}"
                ) from None
        for c in CSV_ERRORS:
            e = vals.get(c, math.nan)
            if math.isfinite(e) and e < 0:
                raise CalibrationError(
                    f"calibrate steady: {str(p)!r} line {lineno}, column {c}: expected an "
                    f"error >= 0, got {e!r}"
                )
        points.append(
            SteadyPoint(
                J=vals["J"],
                phi=vals["phi"],
                mu=vals["mu"],
                J_err=vals.get("J_err", math.nan),
                phi_err=vals.get("phi_err", math.nan),
                mu_err=vals.get("mu_err", math.nan),
                source=f"{p.name}:{lineno}",
            )
        )
    if not points:
        raise CalibrationError(f"calibrate steady: {str(p)!r} has a header but no rows")
    return points


def steady_points(inputs: Sequence, from_strain: float | None = None) -> list[SteadyPoint]:
    """Points from each input: a ``.csv`` file (:func:`read_csv`), a run store or a
    :class:`~granflow.runs.store.Run` (:func:`steady_point`)."""
    from granflow.runs.store import Run

    out = []
    for item in inputs:
        if isinstance(item, SteadyPoint):
            out.append(item)
        elif isinstance(item, Run):
            out.append(steady_point(item, from_strain))
        elif str(item).lower().endswith(".csv"):
            out.extend(read_csv(item))
        else:
            out.append(steady_point(item, from_strain))
    return out


def rheology_table(result: FitResult) -> dict[str, Any]:
    """The ``[rheology]`` table of a steady fit (``law = "power-law"``), checked by building
    the law (``mu_2 >= mu_c`` and the ranges of :class:`~granflow.laws.rheology.PowerLaw`)."""
    from granflow import registry

    table = {"law": "power-law", **{k: float(result.parameters[k]) for k in STEADY_NAMES}}
    try:
        registry.build("rheology", dict(table), "rheology")
    except GranflowError as exc:
        raise CalibrationError(
            f"calibrate steady: the fitted law is not a valid rheology: {exc}"
        ) from None
    return table


# ----------------------------------------------------------------------------- closures

#: the quantities a step response is compared on
QUANTITIES = ("bottom", "height", "profiles")
#: default errors where a run gives none: ``P_p/P_ext`` (bottom and profiles) to
#: ``REL * |value| + ABS``, ``H - H_i`` to ``HEIGHT * H_i``
DEFAULT_P_REL, DEFAULT_P_ABS, DEFAULT_HEIGHT = 0.02, 0.01, 0.005
#: a run's standard error is raised to at least this fraction of the default error (a few
#: realisations may agree by chance at some record)
ERROR_FLOOR = 0.1
#: the paper reports nothing before strain 0.01 (earlier values depend on the stiffness)
MIN_STRAIN = 0.01
#: relative step of the finite-difference Jacobian (in ln x for positive parameters): large
#: enough that the difference stands well above the continuum engine's tolerance noise
DIFF_STEP = 1e-3


#: a run's standard errors are pooled over this many neighbouring records (cells in a
#: profile): the standard error of a few realisations scatters widely from record to record
#: (a chi distribution with n - 1 degrees of freedom), and the smallest ones would otherwise
#: dominate the fit
SMOOTH_RECORDS, SMOOTH_CELLS = 9, 5


def pooled_error(x, width: int) -> np.ndarray:
    """``sqrt(mean(x^2))`` over a centred window of ``width`` points (shorter at the ends),
    NaN ignored (NaN where a window has no finite value): the pooled variance of
    neighbouring standard errors, unbiased where the variance varies slowly."""
    x = np.asarray(x, float)
    h = width // 2
    out = np.full(x.shape, np.nan)
    for i in range(x.size):
        w = x[max(0, i - h) : i + h + 1]
        w = w[np.isfinite(w)]
        if w.size:
            out[i] = math.sqrt(float(np.mean(w * w)))
    return out


def _run_errors(e, default, width: int) -> tuple[np.ndarray, bool]:
    """A run's standard errors ``e`` made usable: unknown ones (NaN, 0) replaced by the
    default, the rest pooled over neighbours (:func:`pooled_error`) and raised to
    :data:`ERROR_FLOOR` times the default. ``(errors, any known)``."""
    e = np.where(_known(e), e, np.nan)
    if not np.isfinite(e).any():
        return default, False
    smooth = pooled_error(e, width)
    ok = np.isfinite(smooth)
    return np.where(ok, np.maximum(smooth, ERROR_FLOOR * default), default), True


def default_p_error(values) -> np.ndarray:
    return DEFAULT_P_REL * np.abs(np.asarray(values, float)) + DEFAULT_P_ABS


@attrs.frozen
class StepData:
    """A run's step response as a closure fit compares it: its continuum twin ``scene`` and
    the data at the strains kept (``[min_strain, max_strain]``), with the errors used.

    ``profiles`` holds ``(strain, y_over_a, Pp_over_Pext, error)`` per profile.
    ``kind`` is ``"dilation"`` (``J_final > J_initial``) or ``"compaction"``.
    """

    name: str
    kind: str
    scene: Any
    H_i: float
    strains: np.ndarray
    bottom: np.ndarray
    bottom_err: np.ndarray
    height: np.ndarray
    height_err: np.ndarray
    profiles: tuple = ()
    quantities: tuple[str, ...] = QUANTITIES
    errors_from: str = "default"
    source: str = ""

    @property
    def n_points(self) -> int:
        n = 0
        if "bottom" in self.quantities:
            n += self.bottom.size
        if "height" in self.quantities:
            n += self.height.size
        if "profiles" in self.quantities:
            n += sum(p[1].size for p in self.profiles)
        return n


def _overrides_dict(overrides) -> dict[str, Any]:
    from granflow.scenetable import parse_override

    if not overrides:
        return {}
    if isinstance(overrides, Mapping):
        return dict(overrides)
    return dict(parse_override(o) for o in overrides)


def _profiles_stderr(run) -> dict[str, np.ndarray]:
    if getattr(run, "_group", None) is None:
        return {}
    return run._read_group("profiles_stderr")


def step_data(
    run,
    *,
    closure=None,
    rheology=None,
    overrides=(),
    quantities: Sequence[str] = QUANTITIES,
    min_strain: float = MIN_STRAIN,
    max_strain: float | None = None,
) -> StepData:
    """The step response of ``run`` (a store path or a Run) and its continuum twin.

    Errors: a realisations store's ``series_stderr/`` for ``P_p(0)/P_ext``, the scatter of
    the members' own ``H - H_i`` for the height, ``profiles_stderr/`` for the profiles
    (pooled over :data:`SMOOTH_RECORDS` neighbouring records or
    :data:`SMOOTH_CELLS` cells, each at least :data:`ERROR_FLOOR` of the default); else the
    defaults
    ``DEFAULT_P_REL |P| + DEFAULT_P_ABS`` and ``DEFAULT_HEIGHT H_i``, stated in the result's
    notes (the errors are then scaled by the misfit, see the module docstring).
    """
    from granflow.study.twin import as_run, continuum_scene, run_name, twin_inputs

    run = as_run(run)
    name = run_name(run)
    bad = [q for q in quantities if q not in QUANTITIES]
    if bad or not quantities:
        raise CalibrationError(
            f"calibrate: expected quantities among {', '.join(QUANTITIES)}, got "
            f"{', '.join(bad) or 'none'}"
        )
    inputs = twin_inputs(run)
    over = _overrides_dict(overrides)
    stored_strain = float((run.scene.get("protocol") or {}).get("strain", math.inf))
    if max_strain is not None and max_strain < stored_strain:
        prot = run.scene.get("protocol") or {}
        rpa = [s for s in prot.get("record_profiles_at", []) if s <= max_strain]
        over.setdefault("protocol.strain", float(max_strain))
        over.setdefault("protocol.record_profiles_at", sorted({*rpa, float(max_strain)}))
        over.setdefault(
            "protocol.first_record", min(float(prot.get("first_record", 1e-4)), max_strain)
        )
    scene = continuum_scene(run, closure=closure, rheology=rheology, overrides=over,
                            inputs=inputs)  # fmt: skip
    J_i, J_f = scene.protocol.J_initial, scene.protocol.J_final
    if J_f == J_i:
        raise CalibrationError(
            f"calibrate: run {name!r} has no step (J_final = J_initial = {J_i:g}): a steady run "
            "does not constrain a closure"
        )
    kind = "dilation" if J_f > J_i else "compaction"
    end = scene.protocol.strain
    s = run.series
    for key in ("strain", "Pp_bottom_over_Pext", "H_over_a"):
        if key not in s:
            raise CalibrationError(f"calibrate: run {name!r}: expected the series {key}, missing")
    strain = np.asarray(s["strain"], float)
    bottom = np.asarray(s["Pp_bottom_over_Pext"], float)
    H = np.asarray(s["H_over_a"], float)
    keep = (strain >= min_strain) & (strain <= end * (1 + 1e-12))
    keep &= np.isfinite(bottom) & np.isfinite(H)
    strain, bottom, H = strain[keep], bottom[keep], H[keep]
    height = H - inputs.H_i
    bottom_err = default_p_error(bottom)
    height_err = np.full(height.shape, DEFAULT_HEIGHT * inputs.H_i)
    used = []
    se = run.series_stderr
    if "Pp_bottom_over_Pext" in se:
        e = np.asarray(se["Pp_bottom_over_Pext"], float)[keep]
        bottom_err, known = _run_errors(e, bottom_err, SMOOTH_RECORDS)
        if known:
            used.append("bottom")
    # (a member still running may hold no record yet)
    members = [m for m in run.members if np.size(m.series.get("H_over_a", ())) > 0]
    if len(members) > 1:
        rows = []
        for m in members:
            ms = np.asarray(m.series["strain"], float)
            mh = np.asarray(m.series["H_over_a"], float)
            h0 = m.at_strain("H_over_a", 0.0)
            rows.append(np.interp(strain, ms, mh) - h0)
        e = np.std(np.array(rows), axis=0, ddof=1) / math.sqrt(len(rows))
        height_err, known = _run_errors(e, height_err, SMOOTH_RECORDS)
        if known:
            used.append("height")
    profiles = []
    prof = run.profiles
    perr = _profiles_stderr(run)
    model_strains = np.asarray(scene.protocol.record_profiles_at, float)
    if prof and np.size(prof.get("strain", ())):
        for k, ps in enumerate(np.asarray(prof["strain"], float)):
            if ps < min_strain or ps > end * (1 + 1e-12):
                continue
            if not np.any(np.isclose(model_strains, ps, rtol=1e-9, atol=1e-12)):
                continue
            y = np.asarray(prof["y_over_a"][k], float)
            P = np.asarray(prof["Pp_over_Pext"][k], float)
            ok = np.isfinite(y) & np.isfinite(P)
            if ok.sum() < 2:
                continue
            err = default_p_error(P[ok])
            if perr and "Pp_over_Pext" in perr and "strain" in perr:
                hit = np.flatnonzero(np.isclose(np.asarray(perr["strain"], float), ps))
                if hit.size:
                    e = np.asarray(perr["Pp_over_Pext"][hit[0]], float)[ok]
                    err, known = _run_errors(e, err, SMOOTH_CELLS)
                    if known and "profiles" not in used:
                        used.append("profiles")
            profiles.append((float(ps), y[ok], P[ok], err))
    n = {"bottom": strain.size, "height": strain.size, "profiles": len(profiles)}
    empty = [q for q in quantities if n[q] == 0]
    if len(empty) == len(quantities):
        raise CalibrationError(
            f"calibrate: run {name!r} has no records or profiles in strain [{min_strain:g}, "
            f"{end:g}] to compare"
        )
    errors_from = "run's standard errors: " + ", ".join(used) if used else "default"
    return StepData(
        name=name,
        kind=kind,
        scene=scene,
        H_i=inputs.H_i,
        strains=strain,
        bottom=bottom,
        bottom_err=bottom_err,
        height=height,
        height_err=height_err,
        profiles=tuple(profiles),
        quantities=tuple(q for q in QUANTITIES if q in quantities),
        errors_from=errors_from,
        source=inputs.source,
    )


def simulate(data: StepData, closure):
    """The twin of ``data`` run in memory with ``closure`` (a built law)."""
    from granflow.runs.run import run as run_scene

    scene = attrs.evolve(data.scene, closure=closure)
    return run_scene(scene, progress=False)


def step_residuals(data: StepData, model) -> np.ndarray:
    """``(model - data) / error`` of ``data``'s quantities, ``model`` a twin's run."""
    s = np.asarray(model.series["strain"], float)
    out = []
    if "bottom" in data.quantities:
        m = np.interp(data.strains, s, np.asarray(model.series["Pp_bottom_over_Pext"], float))
        out.append((m - data.bottom) / data.bottom_err)
    if "height" in data.quantities:
        h = np.asarray(model.series["H_over_a"], float) - data.scene.layer.height_over_a
        out.append((np.interp(data.strains, s, h) - data.height) / data.height_err)
    if "profiles" in data.quantities and data.profiles:
        ms = np.asarray(model.profiles["strain"], float)
        for strain, y, P, err in data.profiles:
            k = int(np.argmin(np.abs(ms - strain)))
            my = np.asarray(model.profiles["y_over_a"][k], float)
            mp = np.asarray(model.profiles["Pp_over_Pext"][k], float)
            ok = np.isfinite(my) & np.isfinite(mp)
            out.append((np.interp(y, my[ok], mp[ok]) - P) / err)
    return np.concatenate(out) if out else np.zeros(0)


def _closure_class(law: str):
    from granflow import registry
    from granflow.errors import LawNotFoundError

    try:
        return registry.get("closure", law)
    except LawNotFoundError as exc:
        raise CalibrationError(f"calibrate: --closure {law!r}: {exc}") from None


def closure_params(
    law: str, base: Mapping[str, Any], fit: Sequence[str] | None, fixed: Sequence[str] = ()
):
    """``(params, values)``: the :class:`Param` list of closure ``law`` (its numeric
    parameters; ``fit`` names the free ones, default ``gamma0`` where the law has it, else
    all but the ``fixed`` ones), the starting values of the free ones and every parameter's
    value (``base`` completed by the law's defaults). A parameter
    the law refuses at a negative value is fitted as ``ln x``."""
    from granflow import registry

    cls = _closure_class(law)
    try:
        default = cls.from_table({}, "closure").to_table()
    except GranflowError:
        default = {}
    values = {k: v for k, v in {**default, **base}.items() if k != "law"}
    numeric = [k for k, v in values.items()
               if isinstance(v, (int, float)) and not isinstance(v, bool)]  # fmt: skip
    if fit:
        bad = [k for k in fit if k not in numeric]
        if bad:
            raise CalibrationError(
                f"calibrate: --fit {bad[0]}: expected a numeric parameter of the closure "
                f"{law!r} ({', '.join(numeric) or 'it has none'}), got {bad[0]!r}"
            )
        names = list(dict.fromkeys(fit))
        both = [k for k in names if k in fixed]
        if both:
            raise CalibrationError(f"calibrate: {both[0]} is both fitted (--fit) and fixed (--fix)")
    else:
        names = ["gamma0"] if "gamma0" in numeric else [k for k in numeric if k not in fixed]
        names = [k for k in names if k not in fixed]
    if not names:
        raise CalibrationError(f"calibrate: the closure {law!r} has no parameter to fit")
    params = []
    for k in names:
        probe = {**values, "law": law, k: -abs(float(values[k])) - 1.0}
        try:
            registry.build("closure", probe, "closure")
            log = False
        except GranflowError:
            log = True
        if log and not float(values[k]) > 0:
            values[k] = 1.0
        lo, hi = (float(values[k]) * 1e-4, float(values[k]) * 1e4) if log else (-math.inf, math.inf)
        params.append(Param(k, log, lo, hi))
    return params, {k: float(values[k]) for k in names}, values


@attrs.frozen
class ClosureCalibration:
    """The fits of :func:`calibrate_closure`: ``runs`` (one :class:`FitResult` per run, in
    the order given), ``groups`` (``"dilation"`` / ``"compaction"``: the runs of each kind
    fitted jointly) and ``joint`` (every run), with the law and its fixed parameters."""

    law: str
    data: tuple[StepData, ...]
    runs: tuple[FitResult, ...]
    groups: dict[str, FitResult]
    joint: FitResult
    base: dict[str, Any]

    def closure_table(self, which: str = "all") -> dict[str, Any]:
        """The ``[closure]`` table of the ``which`` fit (``"all"``, ``"dilation"``,
        ``"compaction"``)."""
        fit = self.pick(which)
        return {"law": self.law, **self.base, **{k: float(v) for k, v in fit.parameters.items()}}

    def pick(self, which: str) -> FitResult:
        if which == "all":
            return self.joint
        if which not in self.groups:
            have = ", ".join(["all", *self.groups])
            raise CalibrationError(
                f"calibrate gamma0: --group {which}: expected one of {have} (the runs given)"
            )
        return self.groups[which]

    def to_json(self, which: str = "all") -> dict[str, Any]:
        out = self.pick(which).to_json()
        out["closure"] = self.closure_table(which)
        out["group"] = which
        out["groups"] = {k: g.to_json() for k, g in self.groups.items()}
        out["runs"] = [
            {"run": d.name, "kind": d.kind, "H_i": d.H_i, "H_i_from": d.source,
             "errors_from": d.errors_from, **r.to_json()}
            for d, r in zip(self.data, self.runs)
        ]  # fmt: skip
        return out


def fit_closure(
    data: Sequence[StepData],
    *,
    law: str | None = None,
    fit: Sequence[str] | None = None,
    fix: Mapping[str, float] | None = None,
    start: Mapping[str, float] | None = None,
    what: str = "calibrate gamma0",
) -> tuple[FitResult, dict[str, Any]]:
    """Fit closure parameters jointly to the step responses ``data`` (their twins run once
    per evaluation each), from ``start`` (default: the first twin's closure, i.e. the run's
    scene's). Returns the fit and the closure's full parameter table."""
    from granflow import registry

    data = list(data)
    if not data:
        raise CalibrationError(f"{what}: expected run stores, got none")
    law = law or data[0].scene.closure.name
    base = data[0].scene.closure.to_table() if data[0].scene.closure.name == law else {}
    base = {k: v for k, v in base.items() if k != "law"}
    fixed_in = dict(fix or {})
    cls = _closure_class(law)
    known = cls.parameter_names()
    fixed_in = _check_fix(fixed_in, known, what)
    base.update(fixed_in)
    params, start_values, values = closure_params(law, base, fit, tuple(fixed_in))
    fixed_vals = {k: float(values[k]) for k in fixed_in}
    for k, v in (start or {}).items():
        if k not in start_values:
            raise CalibrationError(
                f"{what}: --start {k}: expected a fitted parameter ({', '.join(start_values)}), "
                f"got {k!r}"
            )
        start_values[k] = float(v)
    others = {k: v for k, v in values.items() if k not in start_values}

    def build(vals):
        table = {"law": law, **others, **vals}
        closure = registry.build("closure", table, "closure")
        return closure

    sizes = []

    def residuals(vals):
        try:
            closure = build(vals)
        except GranflowError:
            return np.full(sum(d.n_points for d in data), np.inf)
        out = []
        for d in data:
            try:
                out.append(step_residuals(d, simulate(d, closure)))
            except SolverError:
                out.append(np.full(d.n_points, np.inf))
        sizes[:] = [o.size for o in out]
        return np.concatenate(out)

    labels = [f"run {i}: {d.name}" if len(data) > 1 else d.name for i, d in enumerate(data)]

    def blocks(r):
        out, i = {}, 0
        for lab, n in zip(labels, sizes):
            out[lab] = (float(np.sum(r[i : i + n] ** 2)), n)
            i += n
        return out

    defaults = [d.name for d in data if d.errors_from == "default"]
    notes = []
    if defaults:
        notes.append(
            f"default errors (P: {DEFAULT_P_REL:g}|P| + {DEFAULT_P_ABS:g}, H: "
            f"{DEFAULT_HEIGHT:g} H_i) for {len(defaults)} of {len(data)} runs"
        )
    result = weighted_fit(
        residuals,
        params,
        start_values,
        {},
        n_points=sum(d.n_points for d in data),
        what=what,
        diff_step=DIFF_STEP,
        tol=1e-8,
        max_nfev=60,
        blocks=blocks,
        notes=notes,
    )
    full = {**others, **result.parameters}
    # report the fixed parameters of the law beside the fitted ones
    result = attrs.evolve(
        result,
        parameters={**fixed_vals, **result.parameters},
        errors={**{k: 0.0 for k in fixed_vals}, **result.errors},
        fixed=tuple(fixed_vals),
    )
    return result, full


def calibrate_closure(
    runs: Sequence,
    *,
    law: str | None = None,
    fit: Sequence[str] | None = None,
    fix: Mapping[str, float] | None = None,
    start: Mapping[str, float] | None = None,
    rheology=None,
    overrides=(),
    quantities: Sequence[str] = QUANTITIES,
    min_strain: float = MIN_STRAIN,
    max_strain: float | None = None,
) -> ClosureCalibration:
    """Fit closure parameters to the step responses of ``runs`` (paths or Runs): per run,
    per kind (dilations and compactions apart) and jointly.

    ``law`` is the closure (default: the first run's scene closure); ``fit`` the parameters
    to fit (default ``gamma0``), ``fix`` values for the others; ``rheology`` and
    ``overrides`` go to every twin (:func:`granflow.study.twin.continuum_scene`).
    """
    from granflow import registry

    closure = None
    if law is not None:
        cls = _closure_class(law)
        try:
            closure = cls.from_table({}, "closure").to_table()
        except GranflowError:
            closure = {"law": law}
        closure["law"] = law
        closure.update(_check_fix(dict(fix or {}), cls.parameter_names(), "calibrate gamma0"))
        registry.build("closure", dict(closure), "closure")
    data = [
        step_data(r, closure=closure, rheology=rheology, overrides=overrides,
                  quantities=quantities, min_strain=min_strain, max_strain=max_strain)
        for r in runs
    ]  # fmt: skip
    if not data:
        raise CalibrationError("calibrate gamma0: expected run stores, got none")
    per_run = []
    base = None
    for d in data:
        res, full = fit_closure(
            [d], law=law, fit=fit, fix=fix, start=start, what=f"calibrate gamma0 ({d.name})"
        )
        per_run.append(res)
        base = full if base is None else base
    groups = {}
    for kind in ("dilation", "compaction"):
        idx = [i for i, d in enumerate(data) if d.kind == kind]
        if len(idx) == 1:
            groups[kind] = per_run[idx[0]]
        elif idx:
            groups[kind], _ = fit_closure(
                [data[i] for i in idx],
                law=law,
                fit=fit,
                fix=fix,
                start=start,
                what=f"calibrate gamma0 ({kind}s)",
            )
    if len(groups) == 1:
        joint = next(iter(groups.values()))
    else:
        joint, _ = fit_closure(
            data, law=law, fit=fit, fix=fix, start=start, what="calibrate gamma0 (all)"
        )
    law_name = law or data[0].scene.closure.name
    fitted = set(joint.parameters)
    fixed_base = {k: v for k, v in (base or {}).items() if k not in fitted}
    return ClosureCalibration(law_name, tuple(data), tuple(per_run), groups, joint, fixed_base)
