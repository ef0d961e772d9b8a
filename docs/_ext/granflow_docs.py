"""Pages generated when the documentation is built (``docs/_generated/``, not committed).

- ``scenes.rst``: the scene reference, :func:`granflow.scenedoc.reference_rst` (the same
  generator as ``granflow show --doc``), and ``scene.schema.json``,
  :func:`granflow.scenedoc.json_schema` (``granflow show --schema``);
- ``tutorials/``: the gallery. Every ``tutorials/NN_*.py`` is run as a user runs it
  (``python tutorials/NN_name.py OUTDIR``, in a fresh folder of the build directory); its page
  holds its docstring, the figures it wrote, what it printed and its source. A tutorial that
  fails fails the build;
- ``startup.rst.inc``: the table of ``benchmarks/results/startup.json``.

Files are rewritten only when their text changes, so an unchanged page is not read again.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sphinx.errors import ExtensionError
from sphinx.util import logging

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = ROOT / "tutorials"
#: longest a tutorial may run (seconds)
TUTORIAL_TIMEOUT = 900


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def _heading(text: str, char: str, over: bool = False) -> str:
    line = char * len(text)
    return f"{line}\n{text}\n{line}\n" if over else f"{text}\n{line}\n"


# ----------------------------------------------------------------------------- scenes


def scene_pages(gen: Path) -> None:
    from granflow import scenedoc

    ref = scenedoc.reference()
    schema = json.dumps(scenedoc.json_schema(ref), indent=1) + "\n"
    _write(gen / "scene.schema.json", schema)
    text = scenedoc.reference_rst(ref)
    text += (
        "\nJSON Schema\n-----------\n\n"
        ":download:`scene.schema.json <scene.schema.json>` (``granflow show --schema``) "
        "describes the same keys for editors and other tools: types, defaults, bounds, the "
        "choices of each law table. Checks across keys stay with ``granflow.load_scene``.\n"
    )
    _write(gen / "scenes.rst", text)


# ----------------------------------------------------------------------------- tutorials


def _split_docstring(source: str) -> tuple[str, str, int]:
    """(title, body, first line after the docstring) of a tutorial script."""
    tree = ast.parse(source)
    doc = ast.get_docstring(tree) or ""
    first = tree.body[0] if tree.body else None
    end = first.end_lineno if isinstance(first, ast.Expr) else 0
    title, _, body = doc.partition("\n")
    return title.strip(), body.strip("\n"), (end or 0) + 1


def run_tutorial(script: Path, out: Path) -> tuple[str, float]:
    """Run ``script`` into the fresh folder ``out``; its printed output and wall time."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    env = dict(os.environ, MPLBACKEND="Agg")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(script), str(out)],
        cwd=out,
        env=env,
        capture_output=True,
        text=True,
        timeout=TUTORIAL_TIMEOUT,
    )
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise ExtensionError(
            f"tutorial {script.name} failed (exit {proc.returncode}):\n"
            f"{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        )
    text = proc.stdout.replace(str(out), "OUTDIR")
    return text, seconds


def tutorial_pages(gen: Path, work: Path) -> None:
    pages = gen / "tutorials"
    pages.mkdir(parents=True, exist_ok=True)
    items = []
    for script in sorted(TUTORIALS.glob("[0-9][0-9]_*.py")):
        stem = script.stem
        source = script.read_text()
        title, body, code_from = _split_docstring(source)
        out = work / stem
        log.info(f"[granflow_docs] running tutorial {script.name}")
        printed, seconds = run_tutorial(script, out)
        figures = []
        for png in sorted(out.glob("*.png")):
            target = pages / f"{stem}--{png.name}"
            shutil.copyfile(png, target)
            figures.append(target.name)
        _write(pages / f"{stem}.out.txt", printed)
        rel = os.path.relpath(script, pages)
        lines = [f".. _tutorial-{stem}:", "", _heading(title, "=")]
        lines += [body, ""]
        lines += [
            f"Run it with ``python tutorials/{script.name} OUTDIR``; here it took {seconds:.0f} s.",
            "",
        ]
        for fig in figures:
            lines += [f".. figure:: {fig}", "   :width: 100%", ""]
        lines += [_heading("Printed output", "-"), f".. literalinclude:: {stem}.out.txt"]
        lines += ["   :language: text", ""]
        lines += [_heading("Source", "-"), f".. literalinclude:: {rel}", "   :language: python"]
        lines += [f"   :lines: {code_from}-", ""]
        _write(pages / f"{stem}.rst", "\n".join(lines))
        items.append((stem, title, figures[0] if figures else None))

    index = [_heading("Tutorials", "="), ""]
    index += [
        "Each tutorial is a script in ``tutorials/`` that runs from the command line "
        "(``python tutorials/NN_name.py OUTDIR``) and is run again for every build of this "
        "documentation: the figures below are what the current granflow draws. The test "
        "suite runs them too (``tests/test_tutorials.py``).",
        "",
        ".. toctree::",
        "   :hidden:",
        "",
    ]
    index += [f"   {stem}" for stem, _, _ in items]
    index.append("")
    for stem, title, fig in items:
        short = re.sub(r"^Tutorial \d+\s*[—-]\s*", "", title).rstrip(".")
        short = short[:1].upper() + short[1:]
        index += [".. container:: gallery-item", ""]
        if fig:
            index += [
                f"   .. image:: {fig}",
                f"      :target: {stem}.html",
                f"      :alt: {short}",
                "",
            ]
        else:
            index += ["   *(no figure: it prints its checks)*", ""]
        index += [f"   :ref:`{short} <tutorial-{stem}>`", ""]
    _write(pages / "index.rst", "\n".join(index))


# ----------------------------------------------------------------------------- benchmarks


def startup_page(gen: Path) -> None:
    path = ROOT / "benchmarks" / "results" / "startup.json"
    if not path.exists():
        _write(gen / "startup.rst.inc", "*(benchmarks/startup.py has not been run)*\n")
        return
    doc = json.loads(path.read_text())
    rows = doc["rows"]
    lines = [
        f"Measured {doc['date']} at commit ``{doc['commit']}``, {doc['repeats']} interleaved "
        f"rounds, {doc['cpus']} CPUs (load average before: "
        f"{', '.join(f'{x:.1f}' for x in doc.get('load_average_before') or [])}); numba cache "
        f"{doc['numba_cache']}. Target: at most {doc['target_ratio']}x the baseline.",
        "",
        ".. list-table::",
        "   :header-rows: 1",
        "",
        "   * - command",
        "     - median (s)",
        "     - ratio to the baseline",
    ]
    for name, row in rows.items():
        lines += [
            f"   * - {name}",
            f"     - {row['median_s']:.3f}",
            f"     - {row['median_ratio']:.2f}",
        ]
    lines.append("")
    _write(gen / "startup.rst.inc", "\n".join(lines))


# ----------------------------------------------------------------------------- hook


def generate(app) -> None:
    gen = Path(app.srcdir) / "_generated"
    scene_pages(gen)
    startup_page(gen)
    # the tutorials' run stores and figures in a scratch folder (the figures are copied
    # beside their pages): nothing of them is published but the figures
    with tempfile.TemporaryDirectory(prefix="granflow-tutorials-") as work:
        tutorial_pages(gen, Path(work))


def setup(app):
    app.connect("builder-inited", generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
