"""Pictures of a particle run's snapshots: the disks, coloured by a chosen quantity, and movies.

``granflow plot RUN.zarr --particles S [--color-by Q] [--member K] [-o FIG.png]`` draws the
snapshot at strain ``S`` (:mod:`granflow.runs.snapshots`); ``--movie OUT.gif|OUT.mp4`` animates
every snapshot of the run in strain order (GIF through Pillow, which matplotlib always has;
MP4 and the other video formats through ffmpeg, only when it is installed).

Disks are drawn to scale in data units (:class:`matplotlib.collections.EllipseCollection`,
lengths in ``a``), over the periodic width ``0 <= x < l_x`` (a disk crossing ``x = 0`` or
``x = l_x`` is drawn on both sides); the wall disks are grey with a dark edge (coloured by
their own quantity only for ``species``). Colours (:data:`COLOR_BY`):

- ``speed``: ``|U| / (a gammadot)``; ``nonaffine``: ``|U - gammadot y e_x| / (a gammadot)``;
- ``pressure``: the disk's pressure over ``P_ext`` (contact plus lubrication stresslets,
  :func:`granflow.particles.measure.particle_pressures`);
- ``contact`` / ``lubrication``: ``|F| / (P_ext a)``, the net contact or lubrication force on
  the disk (lubrication: lubricated runs only);
- ``species``: small, large, wall.

The colour scale runs from the smallest value to the 99th percentile (one scale for every
frame of a movie), so a few highly loaded disks do not wash the picture out.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError

COLOR_BY = ("speed", "nonaffine", "pressure", "contact", "lubrication", "species")
_LABELS = {
    "speed": r"$|U|/(a\dot\gamma)$",
    "nonaffine": r"$|U - \dot\gamma y\,e_x|/(a\dot\gamma)$",
    "pressure": r"$P_i/P_\mathrm{ext}$",
    "contact": r"$|F^\mathrm{c}_i|/(P_\mathrm{ext}a)$",
    "lubrication": r"$|F^\mathrm{lub}_i|/(P_\mathrm{ext}a)$",
}
_SPECIES_COLORS = ("tab:blue", "tab:orange")
_WALL_FACE, _WALL_EDGE = "0.72", "0.2"
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".avi", ".webm")


def add_arguments(parser) -> None:
    """The particle options of ``granflow plot`` (added to its parser)."""
    parser.add_argument(
        "--particles",
        type=float,
        metavar="S",
        help="draw the particle snapshot at strain S (particle runs; -o sets the file)",
    )
    parser.add_argument(
        "--color-by",
        default="speed",
        metavar="|".join(COLOR_BY),
        help="the disks' colour with --particles / --movie (default speed)",
    )
    parser.add_argument(
        "--movie",
        metavar="OUT.gif|OUT.mp4",
        help="an animation of every particle snapshot (GIF: Pillow; MP4: needs ffmpeg)",
    )
    parser.add_argument("--member", type=int, help="the realisation of a realisations store (0)")


def values_of(snap: dict[str, Any], color_by: str):
    """``(values (n,), label)`` of every disk for ``color_by`` (:data:`COLOR_BY`)."""
    import numpy as np

    if color_by not in COLOR_BY:
        raise GranflowError(f"--color-by {color_by!r}: expected one of {', '.join(COLOR_BY)}")
    if color_by == "species":
        return np.asarray(snap["species"]), "species"
    J = float(snap["J_ext"])
    if color_by == "speed":
        v = np.hypot(*np.asarray(snap["velocity"]).T)
    elif color_by == "nonaffine":
        vel = np.array(snap["velocity"], dtype=float)
        vel[:, 0] -= np.asarray(snap["position"])[:, 1]  # engine units: gammadot = 1
        v = np.hypot(*vel.T)
    elif color_by == "pressure":
        v = np.asarray(snap["pressure_over_Pext"], dtype=float)
    elif color_by == "contact":
        v = np.hypot(*np.asarray(snap["contact_force"]).T) * J
    else:
        if "lubrication_force" not in snap:
            raise GranflowError(
                "--color-by lubrication: this run has no lubrication forces "
                "(particles.lubrication = false); choose one of "
                + ", ".join(c for c in COLOR_BY if c != "lubrication")
            )
        v = np.hypot(*np.asarray(snap["lubrication_force"]).T) * J
    return v, _LABELS[color_by]


def _images(pos, r, lx):
    """Positions and radii with the periodic images of the disks crossing ``x = 0, l_x``, and
    the index of the disk each one is."""
    import numpy as np

    idx = np.arange(r.size)
    left = pos[:, 0] - r < 0.0
    right = pos[:, 0] + r > lx
    extra_l = pos[left] + [lx, 0.0]
    extra_r = pos[right] - [lx, 0.0]
    return (
        np.vstack([pos, extra_l, extra_r]),
        np.concatenate([r, r[left], r[right]]),
        np.concatenate([idx, idx[left], idx[right]]),
    )


def _limits(values_list) -> tuple[float, float]:
    import numpy as np

    allv = np.concatenate([np.ravel(v) for v in values_list])
    allv = allv[np.isfinite(allv)]
    if not allv.size:
        return 0.0, 1.0
    lo, hi = float(allv.min()), float(np.percentile(allv, 99.0))
    if not hi > lo:
        hi = lo + 1.0
    return lo, hi


def draw_snapshot(ax, snap: dict[str, Any], color_by: str = "speed", norm=None, cmap="viridis"):
    """Draw the disks of ``snap`` on ``ax`` (data units ``a``); returns the mobile disks'
    collection (its colour mapping, for a colour bar), or None for ``species``."""
    import numpy as np
    from matplotlib.collections import EllipseCollection

    values, _ = values_of(snap, color_by)
    pos = np.asarray(snap["position"], dtype=float)
    r = np.asarray(snap["radius"], dtype=float)
    lx = float(snap["width_over_a"])
    species = np.asarray(snap["species"])
    xy, rr, idx = _images(pos, r, lx)
    wall = species[idx] >= 2

    def disks(mask, **kw):
        c = EllipseCollection(
            2 * rr[mask], 2 * rr[mask], np.zeros(mask.sum()), units="xy", offsets=xy[mask],
            offset_transform=ax.transData, **kw,
        )  # fmt: skip
        ax.add_collection(c)
        return c

    disks(wall, facecolors=_WALL_FACE, edgecolors=_WALL_EDGE, linewidths=0.6)
    mobile = ~wall
    if color_by == "species":
        colors = np.array(_SPECIES_COLORS)[np.clip(species[idx][mobile], 0, 1)]
        disks(mobile, facecolors=colors, edgecolors="0.15", linewidths=0.3)
        from matplotlib.patches import Patch

        handles = [Patch(color=_SPECIES_COLORS[0], label="small"),
                   Patch(color=_SPECIES_COLORS[1], label="large"),
                   Patch(facecolor=_WALL_FACE, edgecolor=_WALL_EDGE, label="wall")]  # fmt: skip
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        coll = None
    else:
        coll = disks(mobile, edgecolors="0.15", linewidths=0.3, cmap=cmap, norm=norm)
        coll.set_array(np.asarray(values, dtype=float)[idx][mobile])
    y_lo, y_hi = float(np.min(pos[:, 1] - r)), float(np.max(pos[:, 1] + r))
    ax.set_xlim(0.0, lx)
    ax.set_ylim(y_lo - 0.5, y_hi + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$x/a$")
    ax.set_ylabel(r"$y/a$")
    ax.set_title(
        f"strain {float(snap['strain']):g} since the step, $J_\\mathrm{{ext}}$ = "
        f"{float(snap['J_ext']):.3g}, $H/a$ = {float(snap['H_over_a']):.4g}",
        fontsize=9,
    )
    return coll


def _figure(snap):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    lx = float(snap["width_over_a"])
    pos, r = snap["position"], snap["radius"]
    ly = float((pos[:, 1] + r).max() - (pos[:, 1] - r).min()) + 1.0
    width = 7.5
    height = min(11.0, max(3.0, width * ly / lx * 0.85 + 1.0))
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _snapshots(path, member):
    from granflow.export import _run_of

    return _run_of(path, member)


def plot_particles(path, strain: float, out, color_by: str = "speed",
                   member: int | None = None) -> Path:  # fmt: skip
    """Draw the snapshot of ``path`` at ``strain`` into the figure file ``out``."""
    from matplotlib.colors import Normalize

    run = _snapshots(path, member)
    snap = run.snapshot(strain)
    values, label = values_of(snap, color_by)
    fig, ax = _figure(snap)
    norm = None if color_by == "species" else Normalize(*_limits([values]))
    coll = draw_snapshot(ax, snap, color_by, norm)
    if coll is not None:
        fig.colorbar(coll, ax=ax, label=label, extend="max", shrink=0.8)
    out = Path(out)
    fig.savefig(out, dpi=150)
    return out


def particle_movie(path, out, color_by: str = "speed", member: int | None = None,
                   fps: float = 4.0) -> Path:  # fmt: skip
    """Animate every snapshot of ``path`` (strain order) into ``out``: ``.gif`` through
    Pillow, a video (``.mp4`` ...) through ffmpeg (a clear error when it is not installed)."""
    from matplotlib import animation
    from matplotlib.colors import Normalize

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix in VIDEO_SUFFIXES:
        if not animation.writers.is_available("ffmpeg"):
            raise GranflowError(
                f"--movie {str(out)!r}: writing {suffix} needs ffmpeg, which is not installed "
                "(not on PATH, nor set as rcParams['animation.ffmpeg_path']); write a .gif "
                "instead (Pillow, always available) or install ffmpeg"
            )
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise GranflowError(
            f"--movie {str(out)!r}: expected a .gif (Pillow) or a video file "
            f"({', '.join(VIDEO_SUFFIXES)}; needs ffmpeg)"
        )
    run = _snapshots(path, member)
    strains = run.snapshot_strains
    if not strains:
        run.snapshot(0.0)  # raises: no snapshots, and why
    snaps = [run.snapshot(s) for s in strains]
    values = [values_of(s, color_by)[0] for s in snaps]  # (checks color_by first)
    label = values_of(snaps[0], color_by)[1]
    norm = None if color_by == "species" else Normalize(*_limits(values))
    fig, ax = _figure(max(snaps, key=lambda s: float(s["H_over_a"])))
    if norm is not None:  # (a mappable of its own: the frames' collections come and go)
        from matplotlib.cm import ScalarMappable

        sm = ScalarMappable(norm=norm, cmap="viridis")
        fig.colorbar(sm, ax=ax, label=label, extend="max", shrink=0.8)
    y_lo = min(float((s["position"][:, 1] - s["radius"]).min()) for s in snaps) - 0.5
    y_hi = max(float((s["position"][:, 1] + s["radius"]).max()) for s in snaps) + 0.5

    def frame(k):
        ax.clear()
        draw_snapshot(ax, snaps[k], color_by, norm)
        ax.set_ylim(y_lo, y_hi)  # one frame for the whole movie
        return []

    anim = animation.FuncAnimation(fig, frame, frames=len(snaps), blit=False, repeat=False)
    anim.save(str(out), writer=writer, dpi=100)
    return out


def cmd_particles(args) -> int:
    """``granflow plot RUN.zarr --particles S | --movie OUT`` (one run)."""
    runs: Sequence[str] = args.runs
    if len(runs) != 1:
        raise GranflowError(
            f"--particles / --movie draw one run's disks: give one RUN.zarr, got {len(runs)}"
        )
    if args.color_by not in COLOR_BY:
        raise GranflowError(f"--color-by {args.color_by!r}: expected one of {', '.join(COLOR_BY)}")
    path = runs[0]
    if args.movie is not None:
        out = particle_movie(path, args.movie, args.color_by, args.member)
        print(f"granflow: wrote {out}")
    if args.particles is not None:
        out = args.out
        if out is None:
            stem = Path(str(path).rstrip("/")).with_suffix("")
            out = f"{stem}-particles-{float(args.particles):g}.png"
        out = plot_particles(path, args.particles, out, args.color_by, args.member)
        print(f"granflow: wrote {out}")
    return 0
