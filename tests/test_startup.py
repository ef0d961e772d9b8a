"""Start-up: ``import granflow`` and the command's start import only what they use, the unit
registry comes from pint's cache, and plugin discovery reads only the metadata it needs.

(The start-up *time* is measured by ``benchmarks/startup.py``; these tests check the
behaviour that makes it short.)"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import granflow
from granflow import registry, units

HEAVY = ("numpy", "scipy", "pint", "zarr", "numba", "matplotlib", "attrs", "importlib.metadata")


def _modules_after(code: str, env_extra: dict | None = None) -> set[str]:
    """The heavy modules a fresh interpreter has imported after running ``code``."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True
    )
    loaded = set(json.loads(proc.stdout.strip().splitlines()[-1]))
    return {m for m in HEAVY if m in loaded}


def test_import_granflow_imports_no_numerical_or_plotting_library():
    assert _modules_after("import granflow") == set()


def test_version_option_imports_no_numerical_library():
    code = (
        "from granflow.cli import main\ntry:\n    main(['--version'])\nexcept SystemExit:\n    pass"
    )
    assert not _modules_after(code) & {"numpy", "pint", "zarr", "numba", "matplotlib"}


def test_show_loads_no_plotting_or_store_library():
    code = (
        "import contextlib, io\nfrom granflow.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n    main(['show', 'dilation'])"
    )
    assert not _modules_after(code) & {"zarr", "matplotlib"}


def test_the_public_names_resolve_on_first_use_and_are_the_modules_objects():
    from granflow.laws import Closure
    from granflow.runs.run import run
    from granflow.scene import load_scene

    assert granflow.load_scene is load_scene
    assert granflow.run is run
    assert granflow.Closure is Closure
    assert granflow.units is units
    assert isinstance(granflow.__version__, str) and granflow.__version__
    assert {"load_scene", "run", "open_run", "Scene", "units", "__version__"} <= set(dir(granflow))
    assert set(granflow.__all__) <= set(dir(granflow))


def test_an_unknown_attribute_of_granflow_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'lod_scene'"):
        _ = granflow.lod_scene


def test_unit_registry_is_cached_on_disk_and_read_back_equal(tmp_path):
    first = units.make_registry(tmp_path / "pint")
    assert list((tmp_path / "pint").iterdir())  # the parsed definitions were written
    second = units.make_registry(tmp_path / "pint")
    for text, target in (("1 mPa*s", "Pa*s"), ("50 um", "m"), ("1e-3 N/m", "mN/m")):
        a, b = first.Quantity(text).to(target), second.Quantity(text).to(target)
        assert a.magnitude == pytest.approx(b.magnitude, rel=1e-15)
    assert second.Quantity("10 1/s").check("1/[time]")


def test_an_unusable_cache_folder_falls_back_to_parsing(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    reg = units.make_registry(blocker / "pint")  # cannot be created under a file
    assert reg.Quantity("1 mPa*s").to("Pa*s").magnitude == pytest.approx(1e-3)


def test_the_cache_can_be_turned_off_by_the_environment(monkeypatch):
    monkeypatch.setenv(units.CACHE_ENV, "none")
    assert units._cache_folder() is None
    monkeypatch.setenv(units.CACHE_ENV, "/some/folder")
    assert units._cache_folder() == "/some/folder"
    monkeypatch.delenv(units.CACHE_ENV)
    assert units._cache_folder() == ":auto:"


def test_discovery_reads_metadata_only_of_distributions_that_register_laws(monkeypatch):
    """Parsing every installed distribution's metadata (once per group) was most of the
    start-up; only the few that register something in granflow's groups are read now."""
    read = []
    real = registry._dist_name

    def counting(dist):
        read.append(dist)
        return real(dist)

    monkeypatch.setattr(registry, "_dist_name", counting)
    registry.refresh()
    try:
        for kind in registry.GROUPS:
            registry.available(kind)
        dists, by_group = registry._scan()
        registering = {n for entries in by_group.values() for n, _ in entries}
        named = {
            n
            for n, d in enumerate(dists)
            if registry._normal(registry._folder_name(d)) == "granflow"
        }
        assert len(dists) > len(registering | named)  # the environment has other packages
        assert {id(d) for d in read} <= {id(dists[n]) for n in registering | named}
        assert registry.get("closure", "darcy-reynolds").__name__ == "DarcyReynolds"
    finally:
        monkeypatch.undo()
        registry.refresh()


def test_run_writes_its_store_without_importing_plotting_or_cluster_libraries(tmp_path):
    out = tmp_path / "dil.zarr"
    code = (
        "from granflow.cli import main\n"
        f"assert main(['run', 'dilation', '-o', {str(out)!r}, '--quiet']) == 0"
    )
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    loaded = set(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert {"zarr", "numba", "pint"} <= loaded  # what the run needs
    # (pint itself imports dask.base when dask is installed: not granflow's to avoid)
    assert not loaded & {"matplotlib", "xarray", "distributed", "tqdm"}
    run = granflow.open_run(out)
    assert run.status == "complete"
    assert json.loads(json.dumps(run.scene))["engine"]["solver"] == "continuum"
