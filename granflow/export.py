"""``granflow export``: a particle run's snapshots as GSD or extended XYZ (OVITO, ParaView).

One frame per snapshot (:mod:`granflow.runs.snapshots`), in strain order, or the one
``--strain`` names; lengths in units of the mean radius ``a``, velocities in ``a gammadot``,
forces per unit depth in ``eta_f gammadot a`` (the engine's units, as stored).

GSD (:func:`write_gsd`, the ``gsd`` package: ``pip install granflow[export]``)
    A HOOMD-blue schema trajectory, ``configuration.dimensions = 2``, box ``[l_x, L_y, 0, 0,
    0, 0]`` (HOOMD's 2-D box: ``L_z = 0``), the particles' types ``small``, ``large``,
    ``wall``, ``diameter = 2 a_i``, velocities; the layer is shifted to the box centre (GSD
    boxes are centred on the origin: ``x - l_x/2``, ``y - y_mid``, with ``L_y`` the layer and
    its walls plus one diameter each side, so that nothing wraps in y). Per-particle extras as
    ``log/particles/<name>`` (OVITO reads them as particle properties): ``contact_force``,
    ``lubrication_force`` (lubricated runs), ``angular_velocity``, ``pressure_over_Pext``,
    ``wall`` (0 mobile, 1 bottom wall, 2 top wall); per frame ``log/granflow/strain``,
    ``J_ext``, ``H_over_a`` and ``origin`` (the shift ``(l_x/2, y_mid)`` to undo). The x
    direction is periodic as in the run; y is not (walls), which the box cannot say.

Extended XYZ (:func:`write_extxyz`)
    Frames one after the other, each ``N``, then a header line with
    ``Lattice="l_x 0 0 0 L_y 0 0 0 L_z"``, ``Origin="0 y_lo -L_z/2"``, ``pbc="T F F"``,
    ``Properties=species:S:1:pos:R:3:radius:R:1:velo:R:3:omega:R:3:...`` (OVITO's names:
    Particle Type, Position, Radius, Velocity, Angular Velocity; the others are kept as
    named), ``Time`` (the strain), ``strain``, ``J_ext`` and ``H_over_a``, then a line per
    disk. ``species`` is ``small``, ``large`` or ``wall``, ``wall`` 0/1/2 as in GSD.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError

FORMATS = {"gsd": ".gsd", "extxyz": ".xyz"}
#: GSD / extended XYZ particle types, by stored ``species`` (both walls are ``wall``)
TYPES = ("small", "large", "wall")
_TYPEID = (0, 1, 2, 2)
#: the ``wall`` column: 0 mobile, 1 bottom wall, 2 top wall
_WALL = (0, 0, 1, 2)


def _run_of(path, member: int | None):
    """The run (or realisation) whose snapshots to export, with a clear error for a store
    that cannot have any."""
    from granflow.runs.store import open_run

    run = open_run(path)
    if not run.scene.get("particles"):
        raise GranflowError(
            f"{str(path)!r} is a {run.solver or 'continuum'} run: only particle runs keep "
            "particle snapshots"
        )
    members = run.members
    if members:
        k = 0 if member is None else int(member)
        names = [m.path.name for m in members]
        if str(k) not in names:
            raise GranflowError(
                f"--member {k}: {str(path)!r} holds the realisations {', '.join(names)}"
            )
        return members[names.index(str(k))]
    if member is not None and int(member) != 0:
        raise GranflowError(f"--member {member}: {str(path)!r} is a single run (no realisations)")
    return run


def snapshots_of(path, strain: float | None = None, member: int | None = None):
    """The snapshots of a particle run store: all of them in strain order, or the one at
    ``strain``; ``member``: the realisation of a realisations store (default 0)."""
    run = _run_of(path, member)
    strains = run.snapshot_strains
    if strain is not None:
        return [run.snapshot(strain)]  # (the store's error names the stored strains)
    if not strains:
        run.snapshot(0.0)  # raises: no snapshots, and why
    return [run.snapshot(s) for s in strains]


def _layer_box(snap) -> tuple[float, float, float]:
    """``(l_x, y_lo, y_hi)``: the periodic width and the extent of the disks in y."""
    import numpy as np

    pos, r = snap["position"], snap["radius"]
    return float(snap["width_over_a"]), float(np.min(pos[:, 1] - r)), float(np.max(pos[:, 1] + r))


def _vec3(a):
    import numpy as np

    out = np.zeros((a.shape[0], 3))
    out[:, :2] = a
    return out


def write_gsd(snaps: Sequence[dict[str, Any]], out) -> Path:
    """Write ``snaps`` as a GSD trajectory (HOOMD schema, one frame each) at ``out``."""
    import numpy as np

    try:
        import gsd.hoomd
    except ImportError:
        raise GranflowError(
            "--format gsd needs the gsd package: pip install 'granflow[export]' (or gsd>=3); "
            "--format extxyz needs nothing more"
        ) from None
    out = Path(out)
    with gsd.hoomd.open(str(out), mode="w") as traj:
        for k, snap in enumerate(snaps):
            lx, y_lo, y_hi = _layer_box(snap)
            pad = 2.0 * float(np.max(snap["radius"]))
            Ly = (y_hi - y_lo) + 2.0 * pad
            y_mid = 0.5 * (y_lo + y_hi)
            pos = _vec3(snap["position"])
            pos[:, 0] -= 0.5 * lx
            pos[:, 1] -= y_mid
            sp = np.asarray(snap["species"], dtype=np.intp)
            f = gsd.hoomd.Frame()
            f.configuration.step = k
            f.configuration.dimensions = 2
            f.configuration.box = [lx, Ly, 0.0, 0.0, 0.0, 0.0]
            f.particles.N = pos.shape[0]
            f.particles.types = list(TYPES)
            f.particles.typeid = np.array(_TYPEID, dtype=np.uint32)[sp]
            f.particles.position = pos
            f.particles.diameter = 2.0 * np.asarray(snap["radius"])
            f.particles.velocity = _vec3(snap["velocity"])
            log = {
                "particles/contact_force": _vec3(snap["contact_force"]),
                "particles/angular_velocity": np.asarray(snap["angular_velocity"], float),
                "particles/pressure_over_Pext": np.asarray(snap["pressure_over_Pext"], float),
                "particles/wall": np.array(_WALL, dtype=np.int32)[sp],
                "granflow/strain": np.array([float(snap["strain"])]),
                "granflow/J_ext": np.array([float(snap["J_ext"])]),
                "granflow/H_over_a": np.array([float(snap["H_over_a"])]),
                "granflow/origin": np.array([0.5 * lx, y_mid]),
            }
            if "lubrication_force" in snap:
                log["particles/lubrication_force"] = _vec3(snap["lubrication_force"])
            f.log = log
            traj.append(f)
    return out


def _fmt(values) -> list[str]:
    return [" ".join(f"{x:.12g}" for x in row) for row in values]


def write_extxyz(snaps: Sequence[dict[str, Any]], out) -> Path:
    """Write ``snaps`` as extended XYZ frames (OVITO's Lattice/Properties header) at ``out``."""
    import numpy as np

    out = Path(out)
    with open(out, "w", encoding="ascii") as fh:
        for snap in snaps:
            lx, y_lo, y_hi = _layer_box(snap)
            Ly = y_hi - y_lo
            Lz = 2.0 * float(np.max(snap["radius"]))
            sp = np.asarray(snap["species"], dtype=np.intp)
            n = sp.size
            omega = np.zeros((n, 3))
            omega[:, 2] = snap["angular_velocity"]
            cols = [
                ("pos", "R", _vec3(snap["position"])),
                ("radius", "R", np.asarray(snap["radius"], float)[:, None]),
                ("velo", "R", _vec3(snap["velocity"])),
                ("omega", "R", omega),
                ("contact_force", "R", _vec3(snap["contact_force"])),
            ]
            if "lubrication_force" in snap:
                cols.append(("lubrication_force", "R", _vec3(snap["lubrication_force"])))
            cols.append(
                ("pressure_over_Pext", "R", np.asarray(snap["pressure_over_Pext"])[:, None])
            )
            props = "species:S:1:" + ":".join(f"{name}:{t}:{a.shape[1]}" for name, t, a in cols)
            props += ":wall:I:1:id:I:1"
            header = (
                f'Lattice="{lx:.12g} 0 0 0 {Ly:.12g} 0 0 0 {Lz:.12g}" '
                f'Origin="0 {y_lo:.12g} {-0.5 * Lz:.12g}" pbc="T F F" '
                f"Properties={props} Time={float(snap['strain']):.12g} "
                f"strain={float(snap['strain']):.12g} J_ext={float(snap['J_ext']):.12g} "
                f"H_over_a={float(snap['H_over_a']):.12g}"
            )
            table = _fmt(np.hstack([a for _, _, a in cols]))
            names = np.array(TYPES)[np.array(_TYPEID)[sp]]
            wall = np.array(_WALL)[sp]
            fh.write(f"{n}\n{header}\n")
            fh.writelines(f"{names[i]} {table[i]} {wall[i]} {i}\n" for i in range(n))
    return out


def export_run(path, fmt: str, out=None, strain: float | None = None,
               member: int | None = None) -> Path:  # fmt: skip
    """Export the snapshots of the particle run store ``path`` as ``fmt`` (``"gsd"`` or
    ``"extxyz"``) to ``out`` (default: beside the store, ``RUN.gsd`` / ``RUN.xyz``)."""
    if fmt not in FORMATS:
        raise GranflowError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    snaps = snapshots_of(path, strain, member)
    if out is None:
        out = Path(str(path).rstrip("/")).with_suffix(FORMATS[fmt])
    writer = write_gsd if fmt == "gsd" else write_extxyz
    return writer(snaps, out)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``export`` to ``subparsers``."""
    e = subparsers.add_parser(
        "export",
        help="a particle run's snapshots as GSD or extended XYZ (OVITO, ParaView)",
        description=(
            "Write the particle snapshots of RUN.zarr (positions, radii, velocities, contact "
            "and lubrication forces; small, large and wall disks) as a GSD trajectory (HOOMD "
            "schema; needs the gsd package) or extended XYZ frames, one frame per snapshot."
        ),
    )
    e.add_argument("run", metavar="RUN.zarr")
    e.add_argument("--format", required=True, metavar="gsd|extxyz", dest="fmt",
                   help="gsd or extxyz")  # fmt: skip
    e.add_argument("--strain", type=float, help="only the snapshot at this strain since the step")
    e.add_argument("--member", type=int, help="the realisation of a realisations store (0)")
    e.add_argument("-o", "--out", metavar="FILE", help="output file (default RUN.gsd / RUN.xyz)")
    return e


def cmd_export(args) -> int:
    out = export_run(args.run, args.fmt, args.out, args.strain, args.member)
    print(f"granflow: wrote {out}")
    return 0
