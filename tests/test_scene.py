import pytest

import granflow
from granflow.errors import GranflowError, SceneError, UnknownKeyError
from granflow.scene import load_scene
from granflow.scenetable import builtin_scenes, parse_override


@pytest.mark.parametrize("name", ["dilation", "compaction", "jammed"])
def test_builtin_continuum_scenes_load_and_round_trip_through_their_resolved_dict(name):
    scene = load_scene(name)
    again = load_scene(scene.to_dict())
    assert again == scene


def test_builtin_scenes_hold_the_paper_cases():
    d, c, j = (load_scene(n) for n in ("dilation", "compaction", "jammed"))
    assert (d.protocol.J_initial, d.protocol.J_final, d.closure.gamma0) == (1.6e-3, 0.1, 0.48)
    assert d.layer.height_over_a == 33
    assert (c.protocol.J_initial, c.protocol.J_final, c.closure.gamma0) == (1e-2, 1e-4, 0.28)
    assert j.protocol.J_initial == 0 and j.phi_initial == j.rheology.phi_c
    assert {"dilation", "compaction", "jammed"} <= set(builtin_scenes())


def test_overrides_parse_toml_values_and_fall_back_to_strings():
    assert parse_override("protocol.J_final=0.05") == ("protocol.J_final", 0.05)
    assert parse_override("walls.top.kappa=auto") == ("walls.top.kappa", "auto")
    assert parse_override("protocol.record_profiles_at=[0, 1]") == (
        "protocol.record_profiles_at",
        [0, 1],
    )
    scene = load_scene("dilation", ["walls.top.kappa=0", "engine.cells=50"])
    assert scene.walls.top.kappa == 0 and scene.engine.options.cells == 50


def test_changing_a_law_drops_the_old_laws_parameters():
    scene = load_scene("dilation", ["closure.law=steady-state"])
    assert scene.closure.name == "steady-state"


def test_a_pressure_step_is_converted_to_J_with_eta_gammadot_a_over_P():
    # 1 mPa s * 10/s * 50 um = 5e-7 N/m; P_f = 5e-5 N/m gives J_f = 1e-2
    scene = load_scene("dilation", ["protocol.pressure_final=5e-5 N/m"])
    assert scene.protocol.J_final == pytest.approx(1e-2)
    assert scene.protocol.step_by == "pressure"


def test_a_shear_rate_step_scales_J_with_the_shear_rate_at_fixed_pressure():
    scene = load_scene("dilation", ["protocol.shear_rate_final=100 1/s"])
    assert scene.protocol.J_final == pytest.approx(1.6e-2)
    assert scene.protocol.step_by == "shear_rate"


def test_initial_state_may_be_given_as_a_pressure():
    scene = load_scene("dilation", ["protocol.pressure_initial=5e-4 N/m"])
    assert scene.protocol.J_initial == pytest.approx(1e-3)


def test_3d_pressures_are_pressures():
    scene = load_scene("dilation", ["dimension=3", "protocol.pressure_final=1 Pa"])
    assert scene.protocol.J_final == pytest.approx(1e-3 * 10 / 1)
    with pytest.raises(SceneError, match="protocol.pressure_final"):
        load_scene("dilation", ["dimension=3", "protocol.pressure_final=1 N/m"])


@pytest.mark.parametrize(
    ("overrides", "key", "cls"),
    [
        (["suspension.mean_radius=3 s"], "suspension.mean_radius", SceneError),
        (["suspension.fluid_viscosity=2"], "suspension.fluid_viscosity", SceneError),
        (["protocol.J_final=0"], "protocol.J_final", SceneError),
        (["protocol.J_final=-1"], "protocol.J_final", SceneError),
        (["protocol.J_final=5"], "protocol.J_final", SceneError),  # phi_SS(5) < 0
        (["protocol.J_initial=-1e-3"], "protocol.J_initial", SceneError),
        (["rheology.phi_c=1.5"], "rheology.phi_c", SceneError),
        (["closure.gamma0=-1"], "closure.gamma0", SceneError),
        (["closure.law=steady-state", "protocol.J_initial=0"], "protocol.J_initial", SceneError),
        (["closure.gama0=1"], "closure.gama0", UnknownKeyError),
        (["protocol.strian=3"], "protocol.strian", UnknownKeyError),
        (["lyer.height_over_a=3"], "lyer", UnknownKeyError),
        (["layer.height_over_a=-3"], "layer.height_over_a", SceneError),
        (["engine.cells=2"], "engine.cells", SceneError),
        (["engine.solver=contnuum"], "engine.solver", SceneError),
        (["protocol.record_profiles_at=[0, 100]"], "protocol.record_profiles_at[1]", SceneError),
        (["suspension.size_ratio=0"], "suspension.size_ratio", SceneError),
        (["dimension=4"], "dimension", SceneError),
        (["walls.top.law=fixed"], "walls.top.law", SceneError),
    ],
)
def test_every_bad_input_names_its_key(overrides, key, cls):
    with pytest.raises(cls) as info:
        load_scene("dilation", overrides)
    assert key in str(info.value)
    assert "\n" not in str(info.value)


def test_unknown_keys_suggest_the_nearest_known_key():
    with pytest.raises(UnknownKeyError, match="did you mean 'gamma0'"):
        load_scene("dilation", ["closure.gama0=1"])


def test_jammed_start_with_the_steady_state_closure_says_why():
    with pytest.raises(SceneError, match="undefined at phi_c"):
        load_scene("jammed", ["closure.law=steady-state"])


def test_a_missing_scene_file_is_a_clear_error():
    with pytest.raises(GranflowError, match="neither a file nor a built-in"):
        load_scene("no_such_scene.toml")


def test_a_misspelt_builtin_suggests_the_builtin():
    with pytest.raises(GranflowError, match="did you mean the built-in 'dilation'"):
        load_scene("dilaton")


def test_invalid_toml_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[protocol\nJ_final = 1")
    with pytest.raises(GranflowError, match="invalid TOML"):
        load_scene(bad)


def test_scene_file_from_disk_loads_like_the_builtin(tmp_path):
    text = (builtin_scenes()["dilation"]).read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text)
    assert load_scene(path) == load_scene("dilation")
    assert granflow.load_scene(path).source == str(path)


def test_scales_follow_the_suspension_and_protocol():
    s = load_scene("dilation").scales
    assert s.length.to("um").magnitude == pytest.approx(50)
    assert s.stress.to("N/m").magnitude == pytest.approx(1e-3 * 10 * 50e-6)


def test_a_law_change_keeps_the_parameters_given_with_it_in_any_order():
    a = load_scene("dilation", ["closure.gamma0_c=0.4", "closure.law=darcy-reynolds-phi"])
    b = load_scene("dilation", ["closure.law=darcy-reynolds-phi", "closure.gamma0_c=0.4"])
    assert a.closure.gamma0_c == b.closure.gamma0_c == 0.4


def test_a_law_table_without_law_takes_the_default_law():
    scene = load_scene("dilation", ["closure={gamma0=0.3}"])
    assert scene.closure.name == "darcy-reynolds" and scene.closure.gamma0 == 0.3


def test_given_pressures_stay_fixed_when_the_suspension_changes(tmp_path):
    text = (builtin_scenes()["dilation"]).read_text()
    text = text.replace("J_initial = 1.6e-3", 'pressure_initial = "3e-4 N/m"')
    text = text.replace("J_final = 0.1", 'pressure_final = "5e-6 N/m"')
    path = tmp_path / "p.toml"
    path.write_text(text)
    fresh = load_scene(path, ["suspension.fluid_viscosity=2 mPa*s"])
    via_resolved = load_scene(path).with_overrides(["suspension.fluid_viscosity=2 mPa*s"])
    # J = eta gammadot a / P doubles with the viscosity at fixed pressures
    assert fresh.protocol.J_initial == pytest.approx(2 * load_scene(path).protocol.J_initial)
    assert via_resolved == fresh
    assert via_resolved.to_dict()["protocol"]["pressure_final"] == "5e-6 N/m"


def test_auto_resistance_is_kept_as_auto_in_the_resolved_scene():
    scene = load_scene("dilation", ['drag.resistance="auto"'])
    assert scene.to_dict()["drag"]["resistance"] == "auto"
    wider = scene.with_overrides(["suspension.size_ratio=2.0"])
    assert float(wider.drag.resistance(0.5)) == pytest.approx(3 * (1.5 + 0.75))


def test_the_resolved_scene_reports_the_derived_viscous_numbers():
    d = load_scene("dilation", ["protocol.shear_rate_final=100 1/s"]).to_dict()
    assert d["derived"]["J_initial"] == 1.6e-3
    assert d["derived"]["J_final"] == pytest.approx(1.6e-2)
    assert d["protocol"]["shear_rate_final"] == "100 1/s"


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["particles.count=10"], "particles"),
        (["protocol.schedule=3"], "protocol.schedule"),
        (
            ["protocol.schedule=[{strain=0, J=0.1}, {strain=60, J=0.2}]"],
            "protocol.schedule[1].strain",
        ),
        (["protocol.step_by=shear_rate", "protocol.pressure_final=2e-3 N/m"], "protocol.step_by"),
        (["drag.resistance=inf"], "drag.resistance"),
        (["dimension=2.0"], "dimension"),
        (["closure.gamma0=true"], "closure.gamma0"),
        (["closure.gamma0=fast"], "closure.gamma0"),
    ],
)
def test_more_bad_inputs_name_their_key(overrides, key):
    with pytest.raises(SceneError) as info:
        load_scene("dilation", overrides)
    assert f"'{key}'" in str(info.value)


def test_a_jammed_start_cannot_be_a_shear_rate_step():
    with pytest.raises(SceneError, match=r"protocol\.step_by"):
        load_scene("jammed", ["protocol.step_by=shear_rate"])


def test_a_malformed_toml_override_says_so():
    with pytest.raises(GranflowError, match="not valid TOML"):
        load_scene("dilation", ["protocol.schedule=[{strain=0, J=.1}]"])
    assert load_scene("dilation", ["protocol.J_final=.05"]).protocol.J_final == 0.05


def test_a_single_override_string_is_one_override():
    assert load_scene("dilation", "closure.law=steady-state").closure.name == "steady-state"


def test_a_directory_named_like_a_builtin_does_not_hide_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dilation").mkdir()
    assert load_scene("dilation").layer.height_over_a == 33
    (tmp_path / "mine").mkdir()
    with pytest.raises(GranflowError, match="is a directory"):
        load_scene("mine")


def test_quantities_of_another_pint_registry_are_accepted():
    import pint

    other = pint.UnitRegistry()
    scene = load_scene(
        {
            "suspension": {"mean_radius": other.Quantity(40, "um")},
            "protocol": {"J_initial": 1e-3, "J_final": 1e-2},
            "layer": {"height_over_a": 10},
        }
    )
    assert scene.suspension.mean_radius.to("um").magnitude == pytest.approx(40)


def test_records_are_dense_after_every_jump_of_the_schedule():
    p = load_scene(
        "dilation",
        ["protocol.schedule=[{strain=0, J=0.1}, {strain=20, J=1e-3}]", "protocol.strain=30"],
    ).protocol
    r = p.record_strains()
    assert r[0] == 0.0 and r[-1] == 30.0 and list(r) == sorted(set(r))
    after_first = [s for s in r if 0 < s <= 0.01]
    after_second = [s - 20 for s in r if 20 < s <= 20.01]
    assert len(after_second) == len(after_first) > 10
    assert 20.0 in r and set(p.record_profiles_at) <= set(r)


# ----------------------------------------------------------------------------- hostile input


def test_a_utf16_scene_file_is_a_one_line_error_saying_so(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('title = "x"\n', encoding="utf-16")
    with pytest.raises(GranflowError, match="UTF-16 text; TOML files are UTF-8"):
        load_scene(path)


def test_a_latin1_scene_file_names_the_byte_and_its_line(tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes('dimension = 2\ntitle = "café"\n'.encode("latin-1"))
    with pytest.raises(GranflowError, match=r"not UTF-8 text \(byte 0xe9 on line 2\)"):
        load_scene(path)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(builtin_scenes()["dilation"].read_text(), encoding="utf-8-sig")
    assert load_scene(path) == load_scene("dilation")


def test_a_400_digit_integer_is_refused_naming_the_key_not_an_overflow():
    with pytest.raises(SceneError, match=r"'protocol\.strain'.*64-bit range") as info:
        load_scene("dilation", ["protocol.strain=1" + "0" * 400])
    assert len(str(info.value)) < 300


def test_a_2000_deep_list_is_an_error_not_a_recursion_error(tmp_path):
    deep = "[" * 2000 + "]" * 2000
    path = tmp_path / "s.toml"
    path.write_text(f"[protocol]\nrecord_profiles_at = {deep}\n")
    with pytest.raises(GranflowError, match="nested too deeply"):
        load_scene(path)
    with pytest.raises(GranflowError, match="nested too deeply"):
        load_scene("dilation", [f"protocol.record_profiles_at={deep}"])
    nested: list = []
    for _ in range(2000):
        nested = [nested]
    with pytest.raises(SceneError, match="nested at most 32 levels"):
        load_scene({"protocol": {"record_profiles_at": nested}})


@pytest.mark.parametrize("name, kind", [("", "an empty name"), ("/dev/null", "character device")])
def test_an_empty_name_or_a_device_is_not_called_a_directory(name, kind):
    with pytest.raises(GranflowError, match=kind) as info:
        load_scene(name)
    assert "directory" not in str(info.value)


def test_a_tiny_final_pressure_is_blamed_on_the_pressure_given():
    with pytest.raises(SceneError, match=r"'protocol\.pressure_final'.*J = 5e\+23") as info:
        load_scene("dilation", ["protocol.pressure_final=1e-30 N/m"])
    assert "J_final" not in str(info.value) and "1e-30 N/m" in str(info.value)


def test_records_that_cannot_fit_in_memory_are_refused_with_the_estimate(monkeypatch):
    import granflow.scene

    monkeypatch.setattr(granflow.scene, "memory_bytes", lambda: 16e9)
    with pytest.raises(SceneError, match=r"records_per_decade.*5\.7e\+08 records.*16 GB"):
        load_scene("dilation", ["protocol.records_per_decade=100000000"])
    with pytest.raises(SceneError, match=r"engine\.cells.*cells"):
        load_scene("dilation", ["engine.cells=1000000000"])


def test_the_memory_bounds_let_every_legitimate_size_through(monkeypatch):
    import granflow.scene

    monkeypatch.setattr(granflow.scene, "memory_bytes", lambda: 4e9)  # a small laptop
    scene = load_scene("dilation", ["protocol.records_per_decade=20000", "engine.cells=100000"])
    assert granflow.scene.estimated_records(scene.protocol) > 1e5
    assert load_scene("particles-dilation", ["particles.count=100000"]).particles.count == 1e5


def test_the_record_estimate_matches_the_records(monkeypatch):
    from granflow.scene import estimated_records

    for name, sets in (("dilation", []), ("compaction", ["protocol.records_per_decade=200"])):
        protocol = load_scene(name, sets).protocol
        n = len(protocol.record_strains())
        assert n <= estimated_records(protocol) <= 1.2 * n + 20


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("particles.count=1000000000", "particles.count"),
        ("particles.stiffness=inf", "particles.stiffness"),
    ],
)
def test_particle_sizes_and_springs_that_cannot_run_are_refused(monkeypatch, override, fragment):
    import granflow.scene

    monkeypatch.setattr(granflow.scene, "memory_bytes", lambda: 16e9)
    with pytest.raises(SceneError, match=fragment):
        load_scene("particles-dilation", [override])
