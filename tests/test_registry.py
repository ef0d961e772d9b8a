"""The registry never surprises: built-ins come from granflow's own distribution, duplicates
warn, a broken plugin is a one-line PluginError naming it and its distribution."""

from __future__ import annotations

import sys
import textwrap
import warnings

import pytest

from granflow import registry
from granflow.errors import LawNotFoundError, PluginError, SceneError
from granflow.laws.closures import DarcyReynolds, SteadyState


def write_distribution(root, name, entry_points, version="0.1", modules=None):
    """A metadata folder ``NAME-VERSION.dist-info`` (and plugin modules) under ``root``."""
    info = root / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = []
    for group, eps in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in eps.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for module, source in (modules or {}).items():
        (root / f"{module}.py").write_text(textwrap.dedent(source))
    return info


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """Install fake distributions for one test: ``installed(name, {group: {ep: value}},
    modules={module: source})`` puts their metadata first on the path."""
    added = []

    def install(name, entry_points, version="0.1", modules=None):
        root = tmp_path / f"site-{len(added)}"
        write_distribution(root, name, entry_points, version, modules)
        monkeypatch.syspath_prepend(str(root))
        added.extend(modules or ())
        registry.refresh()

    yield install
    for module in added:
        sys.modules.pop(module, None)
    monkeypatch.undo()
    registry.refresh()


PLUGIN = """
    import attrs
    from granflow.laws.closures import SteadyState
    from granflow.laws.drags import Stokes


    @attrs.frozen
    class Exploding(SteadyState):
        def __attrs_post_init__(self):
            raise ZeroDivisionError("the plugin divides by zero")


    @attrs.frozen
    class BadValue(SteadyState):
        def __attrs_post_init__(self):
            raise ValueError("the plugin's own bug, not a scene value")


    @attrs.frozen
    class MyDrag(Stokes):
        pass


    def not_a_class(**kwargs):
        return None
"""


def test_builtin_laws_are_registered_through_entry_points():
    assert {"steady-state", "darcy-reynolds"} <= set(registry.available("closure"))
    assert "power-law" in registry.available("rheology")
    assert {"continuum", "particles"} <= set(registry.available("solver"))
    entry = registry.available("closure")["darcy-reynolds"]
    assert entry.distribution == "granflow" and entry.builtin


def test_granflow_s_own_distribution_is_the_one_that_installed_this_package():
    owners = [d for d in registry._distributions() if registry.owns_package(d)]
    assert owners and all(registry._dist_name(d) == "granflow" for d in owners)


def test_unknown_law_lists_the_known_ones_and_suggests_the_nearest():
    with pytest.raises(LawNotFoundError, match=r"did you mean 'darcy-reynolds'"):
        registry.get("closure", "darcy-reynold")


def test_a_broken_plugin_warns_and_does_not_break_granflow(installed):
    installed("granflow-broken", {"granflow.closures": {"broken": "granflow_no_such_module:C"}})
    with pytest.warns(RuntimeWarning, match="broken"):
        loaded = registry.loadable("closure")
    assert "broken" not in loaded and "darcy-reynolds" in loaded
    # asking for it by name is a clear error naming the plugin, not an ImportError traceback
    with pytest.raises(PluginError, match=r"granflow-broken 0.1.*failed to import"):
        registry.get("closure", "broken")
    # and the built-ins still build
    assert registry.build("closure", {"law": "steady-state"}, "closure").name == "steady-state"


def test_a_duplicate_name_warns_and_keeps_the_builtin(installed):
    installed("granflow-dup", {"granflow.closures": {"steady-state": "x_mod:Other"}})
    with pytest.warns(RuntimeWarning, match="registered twice"):
        entries = registry.available("closure")
    assert entries["steady-state"].value == "granflow.laws.closures:SteadyState"


def test_build_names_the_law_key_when_the_law_is_missing():
    with pytest.raises(SceneError, match=r"closure\.law"):
        registry.build("closure", {"gamma0": 0.3}, "closure")


def test_a_plugin_cannot_shadow_a_builtin_law_even_if_it_is_broken(installed):
    # a plugin registering the built-in's name (here: one that cannot even be imported)
    installed("granflow-shadow", {"granflow.closures": {"darcy-reynolds": "no_such_mod:C"}})
    with pytest.warns(RuntimeWarning, match="registered twice"):
        entry = registry.available("closure")["darcy-reynolds"]
    assert entry.value == "granflow.laws.closures:DarcyReynolds"
    assert [e.value for e in registry.shadowed("closure")] == ["no_such_mod:C"]
    assert registry.build("closure", {"law": "darcy-reynolds"}, "closure").gamma0 == 0.48


def test_a_second_granflow_metadata_folder_first_on_the_path_cannot_replace_the_builtins(
    installed,
):
    # another copy named granflow (a stale checkout) mapping darcy-reynolds to SteadyState
    installed(
        "granflow",
        {"granflow.closures": {"darcy-reynolds": "granflow.laws.closures:SteadyState"}},
        version="9.9",
    )
    with pytest.warns(RuntimeWarning, match=r"registered twice.*another copy"):
        assert registry.get("closure", "darcy-reynolds") is DarcyReynolds
    assert registry.available("closure")["darcy-reynolds"].version == "0.1.0"
    assert registry.own_version() == "0.1.0"  # what run stores record as granflow_version


def test_an_alias_of_a_builtin_class_does_not_rename_the_builtin(installed):
    installed(
        "granflow-alias", {"granflow.closures": {"my-dr": "granflow.laws.closures:DarcyReynolds"}}
    )
    with pytest.warns(RuntimeWarning, match="under another name"):
        law = registry.build("closure", {"law": "my-dr"}, "closure")
    assert DarcyReynolds.name == "darcy-reynolds" and SteadyState.name == "steady-state"
    assert law.to_table()["law"] == "darcy-reynolds"  # stores record the built-in's name


def test_a_plugin_class_takes_its_entry_point_name():
    cls = registry.get("closure", "darcy-reynolds-phi")
    assert cls.name == "darcy-reynolds-phi"


@pytest.mark.parametrize(
    "value, match",
    [
        ("granflow_fake_plugin:not_a_class", r"is not a class but function"),
        ("granflow_fake_plugin:MyDrag", r"a drag, not a closure"),
        ("granflow.laws.closures:Closure", r"abstract class"),
    ],
)
def test_an_entry_point_that_is_not_a_class_of_its_kind_is_a_plugin_error(installed, value, match):
    installed(
        "granflow-fake",
        {"granflow.closures": {"odd": value}},
        modules={"granflow_fake_plugin": PLUGIN},
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(PluginError, match=match) as info:
            registry.build("closure", {"law": "odd"}, "closure")
    assert "granflow-fake 0.1" in str(info.value) and info.value.exit_code == 3


def test_a_plugin_that_raises_when_built_is_a_plugin_error_naming_it(installed):
    installed(
        "granflow-fake",
        {"granflow.closures": {"exploding": "granflow_fake_plugin:Exploding"}},
        modules={"granflow_fake_plugin": PLUGIN},
    )
    with pytest.raises(PluginError, match=r"'exploding'.*granflow-fake 0.1.*ZeroDivisionError"):
        registry.build("closure", {"law": "exploding"}, "closure")


def test_a_plugin_raising_valueerror_when_built_is_a_plugin_error_not_a_scene_error(installed):
    """A ValueError no parameter validator explains is the plugin's failure (exit 3 naming
    it), not the user's scene value (exit 2)."""
    installed(
        "granflow-fake",
        {"granflow.closures": {"bad-value": "granflow_fake_plugin:BadValue"}},
        modules={"granflow_fake_plugin": PLUGIN},
    )
    with pytest.raises(PluginError, match=r"'bad-value'.*granflow-fake 0.1.*own bug") as info:
        registry.build("closure", {"law": "bad-value"}, "closure")
    assert info.value.exit_code == 3
