"""Figures of the paper's kinds from run stores (matplotlib, Agg backend: no screen needed).

:func:`plot_runs` draws, for one or several runs (continuum or particle, it does not matter:
both write the same store schema),

- versus strain since the step (log axis, strain > 0): ``P_p(0)/P_ext`` (the headline of
  the paper and of the tables), ``H/a``,
  ``Pp_mean/P_ext`` and ``tau_mean/P_ext`` (the paper's Fig. 3 kind), with the standard error
  as a band for a realisations store;
- profiles ``P_p(y)/P_ext`` and ``phi(y)`` at the recorded strains (the paper's Fig. 4 kind),
  coloured by strain, one line style per run.

The figure states what was run, from each store's resolved scene rather than its free
``title`` (which overrides do not change): the step in ``J``, ``H_i/a`` of a continuum run,
``N`` and ``l_x/a`` of a particle run (:func:`figure_title`). A run that is not complete says
so in its legend label and in the title (``running: strain 0.3 of 50 so far``). The axes'
scales follow the scene, not the data, so a particle run and a continuum run of the same
scene are drawn on the same kind of axes (:func:`pressure_scale`); when ``J_ext`` changes
after the step (a schedule), it is drawn on the right axis of the bottom-pressure panel.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1)), (0, (1, 1)))

SERIES_PANELS = (
    ("Pp_bottom_over_Pext", r"$P_\mathrm{p}(0)/P_\mathrm{ext}$", "scene"),
    ("H_over_a", r"$H/a$", "linear"),
    ("Pp_mean_over_Pext", r"$\bar P_\mathrm{p}/P_\mathrm{ext}$", "scene"),
    ("tau_mean_over_Pext", r"$\bar\tau/P_\mathrm{ext}$", "scene"),
)

#: a step in ``J`` by at least this factor (either way) draws the pressure panels on log axes
LOG_STEP = 5.0


def _as_runs(runs):
    from granflow.runs.store import Run, open_run

    if isinstance(runs, (str, Path, Run)):
        runs = [runs]
    return [r if isinstance(r, Run) else open_run(r) for r in runs]


def _titles(runs) -> set[str]:
    return {str(r.scene.get("title", "")) for r in runs}


def _labels(runs) -> list[str]:
    """Solver and closure of each run; the store's name is added where that is ambiguous
    (two runs with the same label, or runs of different scenes), and the progress of a run
    that is not complete (``running at strain 0.3 of 50``)."""
    labels = [r.label for r in runs]
    mixed = len(_titles(runs)) > 1
    out = []
    for i, lab in enumerate(labels):
        if mixed or labels.count(lab) > 1:
            path = runs[i].path
            name = path.stem if path is not None else f"#{i + 1}"
            lab = f"{lab} [{name}]"
        progress = _progress(runs[i])
        out.append(f"{lab} ({progress})" if progress else lab)
    return out


def _protocol_J(run) -> tuple[float | None, list[float]]:
    """``J_initial`` and the ``J`` of each segment after the step, from the resolved scene
    (its ``derived`` table; the protocol's keys for a store written before it existed)."""
    derived = run.scene.get("derived") or run.scene.get("protocol", {}) or {}
    J_i = derived.get("J_initial")
    sched = derived.get("schedule") or []
    after = [float(g["J"]) for g in sched if isinstance(g, dict) and _number(g.get("J"))]
    if not after and _number(derived.get("J_final")):
        after = [float(derived["J_final"])]
    return (float(J_i) if _number(J_i) else None), after


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)


def _g(x: float) -> str:
    """A viscous number as the paper writes it: ``1.6e-3``, ``1e-4``, ``0.1``, ``1.05``."""
    if x != 0 and abs(x) <= 0.01:
        mantissa, exponent = f"{x:.2e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{x:.3g}"


def _facts(run) -> str:
    """What a run is, from its resolved scene: the step in ``J`` and the geometry."""
    J_i, after = _protocol_J(run)
    parts = []
    if J_i is not None and after:
        chain = " → ".join(_g(J) for J in [J_i, *after])
        if J_i == 0:
            parts.append(f"jammed start (J_i = 0), then J = {' → '.join(_g(J) for J in after)}")
        elif len(after) > 1:
            parts.append(f"schedule J {chain}")
        elif after[0] == J_i:
            parts.append(f"no step, J = {_g(J_i)}")
        else:
            kind = "dilation" if after[0] > J_i else "compaction"
            parts.append(f"{kind} after a step J {chain}")
    part = run.scene.get("particles")
    layer = run.scene.get("layer")
    if isinstance(part, dict) and part:
        geometry = f"particles: N = {part.get('count', '?')}"
        if _number(part.get("width_over_a")):
            geometry += f", l_x/a = {part['width_over_a']:.3g}"
        parts.append(geometry)
    elif isinstance(layer, dict) and _number(layer.get("height_over_a")):
        parts.append(f"H_i/a = {layer['height_over_a']:.3g}")
    return ", ".join(parts)


def _progress(run) -> str:
    """'' for a complete run; else its status and how far it got (``running at strain 0.31
    of 50``)."""
    status = run.status
    if status == "complete":
        return ""
    s = run.series.get("strain")
    last = float(np.nanmax(s)) if s is not None and np.size(s) else None
    end = (run.scene.get("protocol") or {}).get("strain")
    where = f" at strain {last:.3g}" if last is not None else ""
    if where and _number(end):
        where += f" of {end:.3g}"
    return f"{status or 'unknown status'}{where}"


def figure_title(runs) -> str:
    """The figure's title, from the runs' resolved scenes (not the scenes' free ``title``,
    which ``--set`` overrides leave as it was): ``"dilation after J 0.0016 → 0.1, H_i/a =
    140"``; runs of different steps or geometries name what they share (the legend tells
    them apart). A run still going, or one that stopped early, is named with its progress.
    A scene title that states no number (nothing an override could have made stale) leads
    the line."""
    facts = [_facts(r) for r in runs]
    if len(set(facts)) == 1:
        line = facts[0]
    else:
        line = "several scenes (see the legend)"
    titles = _titles(runs)
    if len(titles) == 1:
        own = titles.pop()
        if own and not re.search(r"\d", own):
            line = f"{own}: {line}" if line else own
    unfinished = [(r.label, _progress(r)) for r in runs]
    unfinished = [(lab, p) for lab, p in unfinished if p]
    if len(unfinished) == 1 and len(runs) == 1:
        line += f"\n{unfinished[0][1]} so far: not a finished run"
    elif unfinished:
        line += "\nnot finished: " + "; ".join(f"{lab} {p}" for lab, p in unfinished)
    return line


def pressure_scale(runs) -> str:
    """``"log"`` or ``"linear"`` for the pressure panels, from the scenes' steps alone (a
    step in ``J`` by :data:`LOG_STEP` or more either way, or a jammed start): a particle run
    and a continuum run of the same scene get the same axes whatever their noise."""
    for r in runs:
        J_i, after = _protocol_J(r)
        if J_i is None or not after:
            continue
        if J_i == 0:
            return "log"
        Js = [J_i, *after]
        if max(Js) / min(Js) >= LOG_STEP:
            return "log"
    return "linear"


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
    """Put ``ax``'s y axis on ``mode`` (``"log"`` or ``"linear"``); on a log axis, values
    <= 0 (the noise of a particle run about a small pressure) cannot be drawn: the panel says
    how many were left out."""
    if mode != "log":
        return
    ax.set_yscale("log")
    _log_labels(ax.yaxis)
    v = np.concatenate([x[np.isfinite(x)] for x in values]) if values else np.array([])
    hidden = int(np.count_nonzero(v <= 0))
    if hidden:
        ax.text(
            0.99,
            0.02,
            f"{hidden} value{'s' if hidden > 1 else ''} <= 0 not shown (log axis)",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=8,
            color="0.35",
        )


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

    pscale = pressure_scale(runs)
    for (name, ylabel, mode), ax in zip(SERIES_PANELS, series_axes):
        mode = pscale if mode == "scene" else mode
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
    # the steady-state model's P_p/P_ext at 0+ (the paper's yellow circles): J(0+)/J_i, which
    # is J_f/J_i for a single step
    ratios = set()
    schedule = False
    for r in runs:
        J_i, after = _protocol_J(r)
        if J_i and after and after[0] > 0:
            ratios.add(after[0] / J_i)
            schedule = schedule or len(after) > 1
    what = r"J_\mathrm{ext}(0^+)/J_\mathrm{i}" if schedule else r"J_\mathrm{f}/J_\mathrm{i}"
    for k, ratio in enumerate(sorted(ratios)):
        series_axes[0].axhline(
            ratio,
            color="0.5",
            ls=":",
            lw=1.2,
            label=rf"${what}$ (steady-state model at $0^+$)" if k == 0 else None,
        )
    _draw_J_ext(series_axes[0], runs, colors)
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
    if pscale == "log":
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
        title = figure_title(runs)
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
    """The pressure profiles on a log axis (the scene's step is large), unless they hold
    values <= 0, which a log axis would drop."""
    v = np.concatenate([x[np.isfinite(x)] for x in values]) if values else np.array([])
    if v.size and v.min() > 0:
        ax.set_xscale("log")
        _log_labels(ax.xaxis)


def _draw_J_ext(ax, runs, colors) -> None:
    """``J_ext(strain)`` on the right axis of ``ax`` when it changes after the step (a
    schedule); a single step needs no panel of its own (the title states it)."""
    drawn = False
    twin = None
    for run, color in zip(runs, colors):
        s, J = run.series.get("strain"), run.series.get("J_ext")
        if s is None or J is None:
            continue
        keep = (s > 0) & np.isfinite(J) & (J > 0)
        if np.count_nonzero(keep) < 2 or np.ptp(np.log(J[keep])) < 1e-9:
            continue
        if twin is None:
            twin = ax.twinx()
            twin.set_yscale("log")
            twin.set_ylabel(r"$J_\mathrm{ext}$ (thin, right axis)", color="0.35")
        twin.plot(s[keep], J[keep], color=color, lw=0.9, ls="-", alpha=0.6)
        drawn = True
    if drawn:
        twin.tick_params(axis="y", colors="0.35")
