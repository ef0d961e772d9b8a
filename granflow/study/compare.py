"""``granflow compare``: one particle scene in all three descriptions of the paper.

:func:`compare` runs the scene's particle ensemble, then both continuum closures
(Darcy–Reynolds and steady-state) on the particle run's own continuum twin
(:func:`granflow.study.twin.continuum_scene`: the layer height and the top wall's resistance
the particles had at the step, the same J schedule and record strains), and writes one run
store per engine and closure in the output folder, a figure of the three overlaid
(:func:`granflow.plot.plot_runs`: P_p(0)/P_ext, H, mean P_p and tau against strain; the
P_p(y) and phi(y) profiles; the particle ensemble with its error bands) and a table of
P_p(0)/P_ext, H/a and the mean P_p/P_ext at strains 0+, 0.01, 0.1, 1, 10 (those the scene
reaches), printed and written as ``compare.json``.

The continuum runs take the particle scene's rheology and closure (its ``[closure]`` table,
e.g. the paper's gamma0) unless a calibrated one is given (``granflow calibrate``'s ``-o``
files, read by :func:`granflow.study.cli.read_law_table`: ``--rheology rheology.toml``,
``--closure closure.toml``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import attrs

from granflow.errors import GranflowError

#: the table's strains (those beyond the scene's end are left out)
TABLE_STRAINS = (0.0, 0.01, 0.1, 1.0, 10.0)
#: the continuum closures compared with the particles
CLOSURES = ("darcy-reynolds", "steady-state")
TABLE_SERIES = ("Pp_bottom_over_Pext", "H_over_a", "Pp_mean_over_Pext")


@attrs.frozen
class Comparison:
    """What :func:`compare` made: the stores (by label), the figure and the table rows."""

    stores: dict[str, Path]
    figure: Path | None
    table: list[dict[str, Any]]
    twin_source: str


def flatten(d, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (a scene table by its dotted keys)."""
    out: dict[str, Any] = {}
    for k, v in dict(d).items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def _resolved_specs(specs) -> list[str]:
    from granflow.states import StateError, parse_spec

    out = []
    for spec in [specs] if isinstance(specs, str) else list(specs):
        try:
            path, strain = parse_spec(spec)
            out.append(f"{path.resolve()}:{strain:g}")
        except (StateError, TypeError):
            out.append(str(spec))
    return out


def _same_scene(stored: dict, scene) -> bool:
    """Whether a store's ``stored`` scene is ``scene``: every stored key equal (through JSON, as
    stored), the ``derived`` table aside. Keys the store does not hold are ignored: a key
    added to granflow after the store was written has a default that keeps the older runs'
    behaviour, so such a store is still a run of this scene. ``particles.start_from`` specs
    compare by the files they name (a relative and an absolute path to one state agree)."""
    from granflow.runs.store import _json

    def norm(d):
        flat = flatten({k: v for k, v in dict(d).items() if k != "derived"})
        if flat.get("particles.start_from"):  # the same kept states, however the paths read
            flat["particles.start_from"] = _resolved_specs(flat["particles.start_from"])
        return {k: json.dumps(v, sort_keys=True, default=str) for k, v in flat.items()}

    old, new = norm(stored), norm(_json(scene.to_dict()))
    return all(k in new and new[k] == v for k, v in old.items())


def run_or_resume(scene, out: Path, *, overwrite: bool, progress: bool):
    """Run ``scene`` into ``out``. A complete store of the same scene there is kept (so the
    same command run again with another --closure or --rheology reuses the particle run), an
    interrupted one of the same scene is resumed; anything else needs ``overwrite``."""
    from granflow.runs.run import run
    from granflow.runs.store import StoreError, open_run

    if out.exists() and not overwrite:
        try:
            stored = open_run(out)
        except StoreError:
            stored = None
        same = stored is not None and _same_scene(stored.scene, scene)
        if same and stored.status == "complete":
            return stored
        if same and stored.status in ("interrupted", "killed", "stale", "failed"):
            return run(None, out, resume=True, progress=progress)
        what = f"a {stored.status} run of another scene" if stored else "not a run store"
        raise GranflowError(f"{str(out)!r} exists ({what}): give another folder or --overwrite")
    return run(scene, out, overwrite=overwrite, progress=progress)


def compare(
    scene,
    out_dir,
    *,
    quick: bool = False,
    rheology: dict[str, Any] | None = None,
    closure: dict[str, Any] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    continuum_overrides: Sequence[str] = (),
) -> Comparison:
    """Run ``scene`` (a particle scene) and both continuum closures on its twin.

    Parameters
    ----------
    scene : Scene
        A scene with ``engine.solver = "particles"``.
    out_dir : path
        Folder for ``particles.zarr``, ``continuum-<closure>.zarr``, ``compare.png`` and
        ``compare.json`` (created).
    quick : bool
        The particle engine's ``--quick`` size (N = 150, a short pre-shear and strain).
    rheology, closure : dict, optional
        Scene tables replacing the scene's rheology and the Darcy–Reynolds closure's
        parameters in the continuum runs (``closure`` is applied to the Darcy–Reynolds run;
        its ``law`` may name another registered rate closure).
    continuum_overrides : sequence of ``"section.key=value"``
        Applied to both continuum twins (e.g. ``engine.cells=100``).
    """
    from granflow.plot import plot_runs
    from granflow.runs.store import open_run
    from granflow.study.twin import continuum_scene, twin_inputs

    if scene.engine.solver != "particles":
        raise GranflowError(
            f"compare runs a particle scene against the continuum models: this scene's "
            f"engine.solver is {scene.engine.solver!r} (try particles-dilation)"
        )
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise GranflowError(f"compare's output {str(out_dir)!r} exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    if quick:
        from granflow.particles.solver import quick_scene

        scene = quick_scene(scene)
    stores = {"particles": out_dir / "particles.zarr"}
    run_or_resume(scene, stores["particles"], overwrite=overwrite, progress=progress)
    part = open_run(stores["particles"])
    inputs = twin_inputs(part)
    runs = [part]
    for law in CLOSURES:
        if law == "darcy-reynolds":
            table = dict(closure) if closure else dict(part.scene.get("closure") or {})
            table.setdefault("law", law)
            if table.get("law") == "steady-state":
                table = {"law": law}
        else:
            table = {"law": law}
        twin = continuum_scene(
            part, closure=table, rheology=rheology, overrides=list(continuum_overrides),
            inputs=inputs,
        )  # fmt: skip
        label = f"continuum-{law}"
        stores[label] = out_dir / f"{label}.zarr"
        from granflow.runs.run import run

        runs.append(run(twin, stores[label], overwrite=True, progress=False))
    rows = table_rows(runs, ["particles", *CLOSURES])
    fig_path = out_dir / "compare.png"
    derived = part.scene.get("derived") or {}
    J_i, J_f = (f"{v:g}" if isinstance(v, (int, float)) else "?"
                for v in (derived.get("J_initial"), derived.get("J_final")))  # fmt: skip
    title = (
        f"J {J_i} -> {J_f}: particles "
        f"(N = {part.scene['particles']['count']}, {len(part.members) or 1} realisation(s)) "
        "against both continuum models on the particles' H_i and kappa"
    )
    plot_runs(runs, fig_path, title=title)
    result = Comparison(stores=stores, figure=fig_path, table=rows, twin_source=inputs.source)
    doc = {
        "stores": {k: str(v) for k, v in stores.items()},
        "twin": {
            "H_i": inputs.H_i,
            "kappa": inputs.kappa,
            "source": inputs.source,
            "phi_particle": inputs.phi_particle,
        },
        "table": rows,
    }
    (out_dir / "compare.json").write_text(json.dumps(doc, indent=1, default=float))
    return result


def table_rows(runs, labels) -> list[dict[str, Any]]:
    """One row per run and table strain: the series of :data:`TABLE_SERIES` there (with the
    standard error of a realisations store), strains beyond a run's end left out."""
    rows = []
    for run, label in zip(runs, labels, strict=True):
        s = run.series.get("strain")
        end = float(s.max()) if s is not None and s.size else -1.0
        for strain in TABLE_STRAINS:
            if strain > end + 1e-12:
                continue
            row: dict[str, Any] = {"run": label, "strain": strain}
            for name in TABLE_SERIES:
                row[name] = run.at_strain(name, strain)
                err = run.series_stderr.get(name)
                if err is not None and err.size:
                    from granflow.runs.store import Run

                    row[name + "_stderr"] = Run(
                        {}, {"strain": run.series["strain"], name: err}
                    ).at_strain(name, strain)
            rows.append(row)
    return rows


def format_table(rows) -> str:
    """The comparison as a plain-text table (strain by strain, one column per run)."""

    def cell(row, name):
        v = row.get(name, math.nan)
        e = row.get(name + "_stderr")
        if v is None or not math.isfinite(v):
            return "-"
        return f"{v:.4g} +- {e:.2g}" if e is not None and math.isfinite(e) else f"{v:.4g}"

    labels = list(dict.fromkeys(r["run"] for r in rows))
    strains = sorted({r["strain"] for r in rows})
    lines = []
    for name in TABLE_SERIES:
        head = [f"{name} at strain", *labels]
        body = []
        for s in strains:
            line = [("0+" if s == 0 else f"{s:g}")]
            for lab in labels:
                r = next((r for r in rows if r["run"] == lab and r["strain"] == s), None)
                line.append(cell(r, name) if r else "-")
            body.append(line)
        widths = [max(len(x) for x in col) for col in zip(head, *body)]
        lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
        lines += ["  ".join(x.ljust(w) for x, w in zip(b, widths)) for b in body]
        lines.append("")
    return "\n".join(lines).rstrip()
