"""The scene reference and the JSON Schema are generated from the validators: they cover
every key the built-in scenes hold, state the defaults load_scene fills in and quote the
errors it raises; and the project's citation, licence and typing marker are in place."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import granflow
from granflow import scenedoc
from granflow.errors import GranflowError, SceneError
from granflow.scene import NO_DEFAULT, SCENE_KEYS
from granflow.scenetable import builtin_scenes, read_scene_table

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ref():
    return scenedoc.reference()


@pytest.fixture(scope="module")
def schema(ref):
    return scenedoc.json_schema(ref)


def _leaves(table, prefix=""):
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and key != "derived":
            yield from _leaves(v, key)
        else:
            yield key


@pytest.mark.parametrize("name", sorted(builtin_scenes()))
def test_every_key_of_a_resolved_builtin_scene_is_in_the_reference(name, ref):
    documented = {k.key for k in ref.keys()}
    resolved = granflow.load_scene(name).to_dict()
    missing = {k for k in _leaves(resolved) if k != "derived"} - documented
    assert not missing


@pytest.mark.parametrize(
    "key",
    [k for k, spec in SCENE_KEYS.items() if spec.default is not NO_DEFAULT and k != "title"],
)
def test_the_documented_default_is_what_load_scene_fills_in(key):
    raw, _ = read_scene_table("dilation")
    section, _, leaf = key.rpartition(".")
    (raw.get(section) if section else raw).pop(leaf, None)
    if key == "protocol.first_record":
        raw["protocol"]["record_profiles_at"] = [0.0]
    resolved = granflow.load_scene(raw).to_dict()
    value = resolved[section][leaf] if section else resolved[leaf]
    default = SCENE_KEYS[key].default
    if SCENE_KEYS[key].kind == "quantity":
        value = granflow.units.Q_(value).to_base_units().magnitude
        default = granflow.units.Q_(default).to_base_units().magnitude
        assert math.isclose(value, default, rel_tol=1e-12)
    elif key == "protocol.record_profiles_at":  # the default list, cut at the run's strain
        assert value == [s for s in default if s <= resolved["protocol"]["strain"]]
    else:
        assert value == default


def test_law_parameter_defaults_are_those_of_a_law_built_from_an_empty_table(ref):
    from granflow import registry

    for section, laws in ref.laws.items():
        for law in laws:
            built = registry.build(scenedoc.LAW_SECTIONS[section], {"law": law.name}, section)
            table = built.to_table()
            for k in law.keys:
                if k.default is not NO_DEFAULT:
                    assert table[k.leaf] == k.default, k.key


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("engine.cells=2", "engine.cells"),
        ("closure.gamma0=-1", "closure.gamma0"),
        ("rheology.phi_c=1.5", "rheology.phi_c"),
        ("walls.top.kappa=-2", "walls.top.kappa"),
        ("engine.max_order=9", "engine.max_order"),
        ("protocol.strain=-1", "protocol.strain"),
        ("suspension.size_ratio=0.5", "suspension.size_ratio"),
        ("protocol.step_by=volume", "protocol.step_by"),
    ],
)
def test_the_reference_quotes_the_error_load_scene_raises(override, key, ref):
    (doc,) = [k for k in ref.keys() if k.key == key and k.law in ("", "darcy-reynolds",
              "power-law", "pressure", "continuum")]  # fmt: skip
    with pytest.raises(SceneError) as err:
        granflow.load_scene("dilation", [override])
    assert err.value.key == key
    assert err.value.expected in doc.expected.split("; ")


def test_a_plugin_law_is_documented_with_its_distribution(ref):
    names = {law.name: law for law in ref.laws["closure"]}
    if "darcy-reynolds-phi" not in names:
        pytest.skip("the example plugin granflow-gamma0-phi is not installed")
    law = names["darcy-reynolds-phi"]
    assert law.distribution == "granflow-gamma0-phi"
    assert {k.leaf for k in law.keys} == {"gamma0_c", "alpha"}
    assert "gamma0_c" in scenedoc.describe("closure.gamma0_c")


def test_describe_a_section_lists_its_laws_and_an_unknown_key_suggests_the_nearest():
    text = scenedoc.describe("closure")
    assert "darcy-reynolds" in text and "steady-state" in text and "closure.gamma0" in text
    with pytest.raises(GranflowError, match="did you mean 'protocol.J_final'"):
        scenedoc.describe("protocol.J_fnal")


def test_reference_rst_has_a_section_per_scene_section(ref):
    text = scenedoc.reference_rst(ref)
    for section in scenedoc.SECTIONS:
        title = f"[{section}]" if section else "Top level"
        assert f"\n{title}\n{'-' * len(title)}\n" in text
    assert 'law = "darcy-reynolds" (default)' in text


# ----------------------------------------------------------------------------- JSON Schema


def _check(schema, value, where="scene"):
    """A small validator of the JSON Schema keywords granflow's schema uses (no dependency);
    raises AssertionError naming the place that does not match."""
    if "anyOf" in schema:
        errors = []
        for branch in schema["anyOf"]:
            try:
                _check(branch, value, where)
                break
            except AssertionError as exc:
                errors.append(str(exc))
        else:
            raise AssertionError(f"{where}: matches no branch ({'; '.join(errors)})")
    kinds = schema.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else kinds
        ok = {
            "string": isinstance(value, str),
            "boolean": isinstance(value, bool),
            "integer": isinstance(value, int) and not isinstance(value, bool),
            "number": isinstance(value, (int, float)) and not isinstance(value, bool),
            "array": isinstance(value, list),
            "object": isinstance(value, dict),
            "null": value is None,
        }
        assert any(ok[k] for k in kinds), f"{where}: {value!r} is not {kinds}"
    if "enum" in schema:
        assert value in schema["enum"], f"{where}: {value!r} not in {schema['enum']}"
    if "const" in schema:
        assert value == schema["const"], f"{where}: {value!r} is not {schema['const']!r}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        for kw, test in (
            ("minimum", lambda v, b: v >= b),
            ("exclusiveMinimum", lambda v, b: v > b),
            ("maximum", lambda v, b: v <= b),
            ("exclusiveMaximum", lambda v, b: v < b),
        ):
            if kw in schema:
                assert test(value, schema[kw]), f"{where}: {value!r} fails {kw} {schema[kw]}"
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for key in schema.get("required", ()):
            assert key in value, f"{where}: lacks {key!r}"
        for key, v in value.items():
            if key in props:
                _check(props[key], v, f"{where}.{key}")
            else:
                assert schema.get("additionalProperties", True), f"{where}: unknown {key!r}"
    if isinstance(value, list):
        assert len(value) >= schema.get("minItems", 0), f"{where}: too few items"
        if "items" in schema:
            for n, v in enumerate(value):
                _check(schema["items"], v, f"{where}[{n}]")


@pytest.mark.parametrize("name", sorted(builtin_scenes()))
def test_builtin_scenes_and_their_resolved_form_satisfy_the_schema(name, schema):
    raw, _ = read_scene_table(name)
    _check(schema, raw)
    _check(schema, json.loads(json.dumps(granflow.load_scene(name).to_dict())))


@pytest.mark.parametrize(
    ("edit", "where"),
    [
        (lambda t: t["closure"].update(gama0=0.3), "closure"),
        (lambda t: t["closure"].update(gamma0="0.3"), "closure"),
        (lambda t: t["closure"].update(gamma0=-0.3), "closure"),
        (lambda t: t["protocol"].update(strain=0), "protocol.strain"),
        (lambda t: t["protocol"].update(step_by="volume"), "protocol.step_by"),
        (lambda t: t["engine"].update(cells=12.5), "engine"),
        (lambda t: t.update(dimension=4), "dimension"),
        (lambda t: t.update(colour="red"), "colour"),
        (lambda t: t["protocol"].update(schedule=[{"strain": 0, "J": -1}]), "protocol.schedule"),
    ],
)
def test_the_schema_refuses_what_load_scene_refuses(edit, where, schema):
    raw, _ = read_scene_table("dilation")
    bad = copy.deepcopy(raw)
    edit(bad)
    with pytest.raises(AssertionError):
        _check(schema, bad)
    with pytest.raises(GranflowError):
        granflow.load_scene(bad)


# ----------------------------------------------------------------------------- CLI


def _granflow(*args):
    return subprocess.run(
        [sys.executable, "-m", "granflow.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_show_doc_prints_a_key_and_show_schema_prints_json():
    proc = _granflow("show", "--doc", "protocol.J_final")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("protocol.J_final  (number; no default)")
    assert "accepts: a viscous number > 0" in proc.stdout
    proc = _granflow("show", "--schema")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["title"] == "granflow scene"


def test_show_doc_of_an_unknown_key_is_one_line_and_exit_2():
    proc = _granflow("show", "--doc", "closure.gama0")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "did you mean 'closure.gamma0'" in proc.stderr


def test_show_without_a_scene_or_with_both_modes_is_an_input_error():
    assert _granflow("show").returncode == 2
    assert _granflow("show", "dilation", "--doc", "protocol").returncode == 2


# ----------------------------------------------------------------------------- project files


def test_citation_cites_the_paper_with_its_authors_and_no_invented_doi():
    text = (ROOT / "CITATION.cff").read_text()
    assert "cff-version: 1.2.0" in text
    assert (
        'title: "Transient flows and migration in granular suspensions: key role of '
        'Reynolds-like dilatancy"' in text
    )
    for name in ("Athani", "Metzger", "Forterre", "Mari"):
        assert f"family-names: {name}" in text
    assert "doi:" not in text.lower()


def test_licence_matches_the_package_metadata_and_the_package_is_typed():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert meta["project"]["license"] == {"text": "MIT"}
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert (ROOT / "granflow" / "py.typed").exists()
    assert "py.typed" in meta["tool"]["setuptools"]["package-data"]["granflow"]
    assert "docs" in meta["project"]["optional-dependencies"]


# ----------------------------------------------------------------------------- the site


@pytest.mark.docs
@pytest.mark.skipif(
    not __import__("os").environ.get("GRANFLOW_DOCS"),
    reason="builds the whole site (runs every tutorial): GRANFLOW_DOCS=1 pytest -m docs",
)
def test_the_documentation_builds_with_warnings_as_errors(tmp_path):
    """The Sphinx build of docs/ with -W (the command of docs/conf.py). Not in .ci/run: in a
    fresh environment the docs extra installs in about 30 s and the build, which runs every
    tutorial, takes 1.5 to 4 minutes on CI's two shared cores."""
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_parser")
    out = tmp_path / "html"
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         str(ROOT / "docs"), str(out)],
        capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    scenes = (out / "_generated" / "scenes.html").read_text()
    assert "gamma0" in scenes and "Accepts" in scenes
    gallery = (out / "_generated" / "tutorials" / "index.html").read_text()
    assert gallery.count('class="gallery-item') == len(list((ROOT / "tutorials").glob("0*.py")))
    assert list((out / "_images").glob("02_nonlocal_collapse*.png"))
    schema = json.loads((ROOT / "docs" / "_generated" / "scene.schema.json").read_text())
    assert schema == json.loads(json.dumps(scenedoc.json_schema()))
