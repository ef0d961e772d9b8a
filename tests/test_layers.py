"""The layers of the package: the engines and the laws import no part of the runs layer."""

import ast
from pathlib import Path

import pytest

import granflow

PACKAGE = Path(granflow.__file__).parent
BELOW_THE_RUNS = ("particles", "continuum", "laws")


def imported_modules(source: str, package: str) -> set[str]:
    """Every module ``source`` (a module of ``package``) imports, at module level or inside a
    function (absolute names; a relative import is resolved against ``package``)."""
    tree = ast.parse(source)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module or ""
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return found


def test_imported_modules_sees_function_level_and_relative_imports():
    source = "def f():\n    from granflow.runs import store\n    from ..runs import lock\n"
    found = imported_modules(source, "granflow.particles")
    assert {"granflow.runs", "granflow.runs.store", "granflow.runs.lock"} <= found


@pytest.mark.parametrize("layer", BELOW_THE_RUNS)
def test_engines_and_laws_import_nothing_of_the_runs_layer(layer):
    offenders = {}
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        package = ".".join(path.relative_to(PACKAGE.parent).parts[:-1])
        found = imported_modules(path.read_text(), package)
        bad = sorted(m for m in found if m == "granflow.runs" or m.startswith("granflow.runs."))
        if bad:
            offenders[str(path.relative_to(PACKAGE))] = bad
    assert not offenders, f"modules below the runs layer import it: {offenders}"
