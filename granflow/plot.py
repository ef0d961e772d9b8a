"""Figures of the paper's kinds from run stores (matplotlib, Agg backend: no screen needed).

:func:`plot_runs` draws, for one or several runs (continuum or particle, it does not matter:
both write the same store schema),

- versus strain since the step (log axis, strain > 0): ``P_p(0)/P_ext`` (the headline of
  the paper and of the tables), ``H/a``,
  ``Pp_mean/P_ext`` and ``tau_mean/P_ext`` (the paper's Fig. 3 kind), with the standard error
  as a band for a realisations store;
- profiles ``P_p(y)/P_ext`` and ``phi(y)`` at the recorded strains (the paper's Fig. 4 kind),
  coloured by strain, one line style per run.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 1)))

SERIES_PANELS = (
    ("Pp_bottom_over_Pext", r"$P_\mathrm{p}(0)/P_\mathrm{ext}$", "auto"),
    ("H_over_a", r"$H/a$", "linear"),
    ("Pp_mean_over_Pext", r"$\bar P_\mathrm{p}/P_\mathrm{ext}$", "auto"),
    ("tau_mean_over_Pext", r"$\bar\tau/P_\mathrm{ext}$", "auto"),
)


def _as_runs(runs):
    from granflow.runs.store import Run, open_run

    if isinstance(runs, (str, Path, Run)):
        runs = [runs]
    return [r if isinstance(r, Run) else open_run(r) for r in runs]


def _titles(runs) -> set[str]:
    return {str(r.scene.get("title", "")) for r in runs}


def _labels(runs) -> list[str]:
    """Solver and closure of each run; the store's name is added where that is ambiguous
    (two runs with the same label, or runs of different scenes)."""
    labels = [r.label for r in runs]
    mixed = len(_titles(runs)) > 1
    out = []
    for i, lab in enumerate(labels):
        if mixed or labels.count(lab) > 1:
            path = runs[i].path
            name = path.stem if path is not None else f"#{i + 1}"
            lab = f"{lab} [{name}]"
        out.append(lab)
    return out


def _log_labels(axis) -> None:
    """Plain numbers on a log axis; minor ticks labelled at 2 and 5 times a power of ten."""
    from matplotlib.ticker import FuncFormatter

    def major(v, _pos):
        return f"{v:g}"

    def minor(v, _pos):
        if v <= 0:
            return ""
        m = v / 10 ** np.floor(np.log10(v) + 1e-9)
        return f"{v:g}" if min(abs(m - 2), abs(m - 5)) < 1e-6 else ""

    axis.set_major_formatter(FuncFormatter(major))
    axis.set_minor_formatter(FuncFormatter(minor))


def _scale(ax, values: list[np.ndarray], mode: str) -> None:
    if mode == "log":
        ax.set_yscale("log")
        return
    if mode != "auto":
        return
    v = np.concatenate([x[np.isfinite(x)] for x in values]) if values else np.array([])
    if v.size and v.min() > 0 and v.max() / v.min() > 20:
        ax.set_yscale("log")
        _log_labels(ax.yaxis)


def plot_runs(runs, out=None, *, title: str | None = None):
    """Draw the series and profiles of one or several runs.

    Parameters
    ----------
    runs : Run, path, or a sequence of them
        Run stores (paths) or :class:`~granflow.runs.store.Run` objects.
    out : str or Path, optional
        Write the figure there (PNG, PDF, SVG ... by its suffix).
    title : str, optional
        Figure title (default: the first run's scene title).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib
    from matplotlib.figure import Figure  # no pyplot: the user's backend is left alone
    from matplotlib.lines import Line2D

    runs = _as_runs(runs)
    if not runs:
        raise ValueError("plot_runs needs at least one run")
    empty = [r for r in runs if not np.size(r.series.get("strain", ()))]
    if empty:
        from granflow.errors import GranflowError

        where = empty[0].path if empty[0].path is not None else "<memory>"
        raise GranflowError(f"run {str(where)!r} has no records to plot ({empty[0].status})")
    labels = _labels(runs)
    colors = [f"C{i % 10}" for i in range(len(runs))]

    fig = Figure(figsize=(15, 9), layout="constrained")
    axes = fig.subplots(2, 3)
    series_axes = [axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]]
    ax_pp, ax_phi = axes[0, 2], axes[1, 2]

    for (name, ylabel, mode), ax in zip(SERIES_PANELS, series_axes):
        drawn = []
        for run, label, color in zip(runs, labels, colors):
            s = run.series.get("strain")
            v = run.series.get(name)
            if s is None or v is None:
                continue
            keep = (s > 0) & np.isfinite(v)
            if not keep.any():
                continue
            ax.plot(s[keep], v[keep], color=color, lw=1.8, label=label)
            err = run.series_stderr.get(name)
            if err is not None and err.shape == v.shape:
                e = np.where(np.isfinite(err), err, 0.0)[keep]
                ax.fill_between(s[keep], v[keep] - e, v[keep] + e, color=color, alpha=0.25, lw=0)
            drawn.append(v[keep])
        ax.set_xscale("log")
        _scale(ax, drawn, mode)
        ax.set_xlabel(r"strain since the step $\gamma$")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="major", alpha=0.3)
    # the steady-state model's P_p/P_ext at 0+ (the paper's yellow circles): J_f / J_i
    ratios = set()
    for r in runs:
        derived = r.scene.get("derived") or r.scene.get("protocol", {})
        J_i, J_f = derived.get("J_initial"), derived.get("J_final")
        if isinstance(J_i, (int, float)) and isinstance(J_f, (int, float)) and J_i > 0 < J_f:
            ratios.add(float(J_f) / float(J_i))
    for k, ratio in enumerate(sorted(ratios)):
        series_axes[0].axhline(
            ratio,
            color="0.5",
            ls=":",
            lw=1.2,
            label=r"$J_\mathrm{f}/J_\mathrm{i}$ (steady-state model at $0^+$)" if k == 0 else None,
        )
    series_axes[0].legend(loc="best", fontsize=9)
    series_axes[0].set_title("bottom particle pressure")
    series_axes[1].set_title("layer height")
    series_axes[2].set_title("mean particle pressure")
    series_axes[3].set_title("mean shear stress")

    # profiles: colour = strain, line style = run
    strains = sorted({float(x) for r in runs for x in np.atleast_1d(r.profiles.get("strain", []))})
    cmap = matplotlib.colormaps["viridis"]
    scol = {s: cmap(i / max(len(strains) - 1, 1) * 0.9) for i, s in enumerate(strains)}
    pp_values = []
    for r_i, run in enumerate(runs):
        prof = run.profiles
        if not prof or prof.get("strain") is None or prof["strain"].size == 0:
            continue
        ls = LINESTYLES[r_i % len(LINESTYLES)]
        for k, s in enumerate(prof["strain"]):
            y = prof["y_over_a"][k]
            ok = np.isfinite(y)
            c = scol[float(s)]
            pp = prof["Pp_over_Pext"][k][ok]
            ax_pp.plot(pp, y[ok], color=c, ls=ls, lw=1.6)
            ax_phi.plot(prof["phi"][k][ok], y[ok], color=c, ls=ls, lw=1.6)
            pp_values.append(pp)
    refs = _steady_references(runs)
    if refs is not None:
        phi_i, phi_f, p_i = refs
        ax_phi.axvline(phi_i, color="tab:red", ls=(0, (2, 2)), lw=1.2)
        ax_phi.axvline(phi_f, color="k", ls=(0, (2, 2)), lw=1.2)
        ax_pp.axvline(1.0, color="k", ls=(0, (2, 2)), lw=1.2)
        pp_values.append(np.array([1.0]))
        if p_i is not None:  # the steady state at J_i, in units of the new P_ext: J_f/J_i
            ax_pp.axvline(p_i, color="tab:red", ls=(0, (2, 2)), lw=1.2)
            pp_values.append(np.array([p_i]))
    _scale_x(ax_pp, pp_values)
    for ax, xlabel, t in (
        (ax_pp, r"$P_\mathrm{p}(y)/P_\mathrm{ext}$", "particle pressure profiles"),
        (ax_phi, r"$\phi(y)$", "area fraction profiles"),
    ):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(r"$y/a$")
        ax.set_title(t)
        ax.grid(True, alpha=0.3)
    if strains:
        handles = [
            Line2D([], [], color=scol[s], lw=2, label=("0+" if s == 0 else f"{s:g}"))
            for s in strains
        ]
        if refs is not None:
            handles += [
                Line2D([], [], color="tab:red", ls=(0, (2, 2)), label="steady state at $J_i$"),
                Line2D([], [], color="k", ls=(0, (2, 2)), label="steady state at $J_f$"),
            ]
        ax_pp.legend(
            handles=handles, title=r"strain $\gamma$", fontsize=8, loc="best", framealpha=0.7
        )
    if len(runs) > 1:
        handles = [
            Line2D([], [], color="0.3", ls=LINESTYLES[i % len(LINESTYLES)], lw=1.6, label=lab)
            for i, lab in enumerate(labels)
        ]
        ax_phi.legend(handles=handles, fontsize=8, loc="best")

    if title is None:
        titles = _titles(runs)
        title = titles.pop() if len(titles) == 1 else ""  # several scenes: see the legend
    fig.suptitle(title, fontsize=12)
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=110)
    return fig


def _steady_references(runs) -> tuple[float, float, float | None] | None:
    """``phi_SS(J_i)``, ``phi_SS(J_f)`` and ``J_f/J_i`` (the initial steady pressure over the
    new ``P_ext``; None for a jammed start) when every run has the same single step and
    rheology (the paper's initial and final steady-state profiles), else None."""
    keys = set()
    for r in runs:
        # resolved J values (the protocol may give the step as pressures or shear rates)
        p = r.scene.get("derived") or r.scene.get("protocol", {})
        sched = p.get("schedule") or []
        if len(sched) != 1:
            return None
        keys.add((p.get("J_initial"), sched[0].get("J"), repr(r.scene.get("rheology"))))
    if len(keys) != 1:
        return None
    J_i, J_f, _ = keys.pop()
    try:
        from granflow import registry

        rheology = registry.build("rheology", runs[0].scene["rheology"], "rheology")
        phi_i = float(rheology.phi_c if not J_i else rheology.phi_ss(J_i))
        return phi_i, float(rheology.phi_ss(J_f)), (J_f / J_i if J_i else None)
    except Exception:  # a rheology plugin not installed here: no reference lines
        return None


def _scale_x(ax, values: Sequence[np.ndarray]) -> None:
    v = np.concatenate([x[np.isfinite(x)] for x in values]) if values else np.array([])
    if v.size and v.min() > 0 and v.max() / v.min() > 20:
        ax.set_xscale("log")
        _log_labels(ax.xaxis)
