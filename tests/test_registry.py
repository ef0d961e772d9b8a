from importlib.metadata import EntryPoint

import pytest

from granflow import registry
from granflow.errors import LawNotFoundError, SceneError


@pytest.fixture
def fake_group(monkeypatch):
    """Register extra entry points in granflow.closures for one test."""
    real = registry.entry_points

    def install(*extra):
        def fake(group):
            eps = list(real(group=group))
            if group == "granflow.closures":
                eps += [EntryPoint(name, value, group) for name, value in extra]
            return eps

        monkeypatch.setattr(registry, "entry_points", fake)
        registry.refresh()

    yield install
    monkeypatch.setattr(registry, "entry_points", real)
    registry.refresh()


def test_builtin_laws_are_registered_through_entry_points():
    assert {"steady-state", "darcy-reynolds"} <= set(registry.available("closure"))
    assert "power-law" in registry.available("rheology")
    assert {"continuum", "particles"} <= set(registry.available("solver"))
    entry = registry.available("closure")["darcy-reynolds"]
    assert entry.distribution == "granflow"


def test_unknown_law_lists_the_known_ones_and_suggests_the_nearest():
    with pytest.raises(LawNotFoundError, match=r"did you mean 'darcy-reynolds'"):
        registry.get("closure", "darcy-reynold")


def test_a_broken_plugin_warns_and_does_not_break_granflow(fake_group):
    fake_group(("broken", "granflow_no_such_module:Closure"))
    with pytest.warns(RuntimeWarning, match="broken"):
        loaded = registry.loadable("closure")
    assert "broken" not in loaded and "darcy-reynolds" in loaded
    # asking for it by name is a clear error, not an ImportError traceback
    with pytest.raises(LawNotFoundError, match="failed to import"):
        registry.get("closure", "broken")
    # and the built-ins still build
    assert registry.build("closure", {"law": "steady-state"}, "closure").name == "steady-state"


def test_a_duplicate_name_warns_and_keeps_the_first(fake_group):
    fake_group(("steady-state", "granflow.laws.closures:DarcyReynolds"))
    with pytest.warns(RuntimeWarning, match="registered twice"):
        entries = registry.available("closure")
    assert entries["steady-state"].value == "granflow.laws.closures:SteadyState"


def test_build_names_the_law_key_when_the_law_is_missing():
    with pytest.raises(SceneError, match=r"closure\.law"):
        registry.build("closure", {"gamma0": 0.3}, "closure")


def test_a_plugin_cannot_shadow_a_builtin_law_even_if_it_is_broken(fake_group):
    # a plugin registering the built-in's name (here: one that cannot even be imported)
    fake_group(("darcy-reynolds", "granflow_no_such_module:Closure"))
    with pytest.warns(RuntimeWarning, match="registered twice"):
        entry = registry.available("closure")["darcy-reynolds"]
    assert entry.value == "granflow.laws.closures:DarcyReynolds"
    assert [e.value for e in registry.shadowed("closure")] == ["granflow_no_such_module:Closure"]
    assert registry.build("closure", {"law": "darcy-reynolds"}, "closure").gamma0 == 0.48
