"""Each parameter is declared once, on a typed field (``sphks.parameters.parameter``): the
config's physics, run, sweep and calibration keys are generated from those fields, and the
rules that check each kind of range behave as their allowed text says."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sphks.batch import Member
from sphks.calibration_settings import CALIBRATION, Settings
from sphks.config import SCHEMA, ConfigError, physics_options, validate
from sphks.geometry.common import SWEPT_PHYSICS, PhysicsOptions
from sphks.io.sweep_file import MEMBER_FIELDS
from sphks.parameters import (declarations, increasing_pair, integer, keys_of, number_range,
                              numbers, positive, subset)
from sphks.sweep import SWEEP_KEYS

PACKAGE = Path(__file__).parent.parent / "sphks"


def test_every_physics_key_is_a_physics_options_field_and_back():
    fields = {f.name for f in dataclasses.fields(PhysicsOptions)}
    declared = declarations(PhysicsOptions)
    assert set(declared) == fields                       # every field is declared
    assert set(SCHEMA["physics"]) == {n for n, d in declared.items() if d.section == "physics"}
    from_run = {n for n, d in declared.items() if d.section == "run"}
    assert from_run == {"cfl", "dt", "neighbor_skin"} and from_run <= set(SCHEMA["run"])
    for name, d in declared.items():
        key = SCHEMA[d.section][name]
        field = PhysicsOptions.__dataclass_fields__[name]
        assert (key.default, key.doc, key.unit, key.allowed) == (
            field.default, d.doc, d.unit, d.rule.allowed)


def test_every_settings_field_has_exactly_one_calibration_key():
    declared = declarations(Settings)
    assert set(declared) == {f.name for f in dataclasses.fields(Settings)}
    in_config = [n for n, d in declared.items() if d.section == CALIBRATION]
    assert set(SCHEMA[CALIBRATION]) == set(in_config) | {"output"}   # the report's file
    assert set(declared) - set(in_config) == {"steps_per_chunk"}     # read from [run]
    assert "steps_per_chunk" in SCHEMA["run"]


def test_the_sweep_lists_come_from_the_swept_fields():
    assert SWEPT_PHYSICS == ("wall_strength", "wall_range", "wall_roughness")
    for name in SWEPT_PHYSICS:
        d = declarations(PhysicsOptions)[name]
        assert SCHEMA["sweep"][name].allowed == d.sweep.allowed
        assert SCHEMA["sweep"][name].unit == d.unit
    # a member, the sweep file and the sweep's keys list the same varied quantities in order
    # (the member's initial velocity is no swept key; k_s follows it, with its default)
    varied = tuple(name for name in Member._fields if name != "initial_velocity")
    assert varied == SWEEP_KEYS == MEMBER_FIELDS
    assert Member._fields[-1] == "wall_roughness" and Member._field_defaults["wall_roughness"] == 0
    assert SWEEP_KEYS[-len(SWEPT_PHYSICS):] == SWEPT_PHYSICS
    assert set(SWEEP_KEYS) <= set(SCHEMA["sweep"])


def test_no_declared_parameter_is_written_again_as_a_config_key():
    # a key's doc is written once, on its field: neither config.py's source nor another
    # section holds it again
    source = (PACKAGE / "config.py").read_text()
    keys = [(f"{s}.{n}", k) for s, ks in SCHEMA.items() for n, k in ks.items()]
    for cls in (PhysicsOptions, Settings):
        for name, d in declarations(cls).items():
            assert d.doc[:24] not in source, name
            owners = [where for where, k in keys if k.doc == d.doc]
            assert owners == ([f"{d.section}.{name}"] if d.section else []), (name, owners)
    # and the config maps every field onto PhysicsOptions without naming it
    cfg = validate({"case": {"geometry": "periodic_box"},
                    "physics": {"wall_strength": 3.0, "gravity": [0, -1]}, "run": {"cfl": 0.1}})
    options = physics_options(cfg)
    assert (options.wall_strength, options.gravity, options.cfl) == (3.0, (0.0, -1.0), 0.1)


def test_a_config_default_is_the_fields_default():
    cfg = validate({"case": {"geometry": "periodic_box"}})
    assert physics_options(cfg) == PhysicsOptions()
    cal = cfg[CALIBRATION]
    for name, key in keys_of(Settings, CALIBRATION).items():
        field = Settings.__dataclass_fields__[name]
        default = None if field.default is dataclasses.MISSING else field.default
        assert cal[name] == (list(default) if isinstance(default, tuple) else default)


@pytest.mark.parametrize("rule, good, bad", [
    (positive(), [1e-9, 5], [0, -1, math.inf]),
    (number_range(0.0, 1.0, lo_open=True), [1.0, 0.5], [0.0, 1.5, math.nan]),
    (number_range(0.0, 1.0, hi_open=True), [0.0], [1.0]),
    (integer(1), [1, 7], [0]),
    (integer(1, 3), [1, 3], [0, 4]),
    (numbers(0.0, 1.0, ""), [[0.5]], [[], [0.0], [1.0], [True], [math.nan]]),
    (increasing_pair(), [[0, 1]], [[1, 0], [0, 0], [0], [0, math.inf]]),
    (subset(("a", "b")), [["a"], ["b", "a"]], [[], ["c"]]),
])
def test_each_rule_accepts_and_refuses_what_it_says(rule, good, bad):
    assert all(rule.check(v) for v in good)
    assert not any(rule.check(v) for v in bad)


def test_a_refused_value_names_the_key_value_and_the_rule_text():
    with pytest.raises(ConfigError) as err:
        validate({"case": {"geometry": "periodic_box"}, "physics": {"smoothing_ratio": 4.0}})
    assert str(err.value) == "physics.smoothing_ratio = 4.0: a number in [1.0, 3.0]"
    with pytest.raises(ConfigError) as err:
        validate({"case": {"geometry": "periodic_box"}, "sweep": {"wall_range": [0.0]}})
    assert str(err.value) == "sweep.wall_range = [0.0]: a list of numbers > 0"


@pytest.mark.parametrize("name, value", [
    ("target_n", 2.0), ("optimise", ["height"]), ("gradient", "exact"),
    ("elevation_bounds", [0.02, 0.01]), ("max_iterations", 0)])
def test_settings_built_without_a_config_are_refused_as_the_config_refuses_them(name, value):
    from sphks.parameters import check_fields

    with pytest.raises(ConfigError) as from_config:
        validate({"case": {"geometry": "periodic_box"}, CALIBRATION: {name: value}})
    base = dict(target_n=0.02, elevation_bounds=(0.0, 0.01), spacing_bounds=(0.04, 0.08))
    with pytest.raises(ValueError) as from_library:
        check_fields(Settings(**{**base, name: value}))
    assert str(from_library.value) == str(from_config.value)
    check_fields(Settings(**base))   # and the valid settings pass


def test_the_bounds_rule_is_one_function_for_the_config_and_the_calibrator():
    settings = Settings(target_n=0.02, elevation_bounds=(0.0, 0.01), spacing_bounds=(0.04, 0.08))
    assert settings.bounds_problem((0.004, 0.05), depth=0.1, boundary_spacing=0.005) is None
    key, value, allowed = settings.bounds_problem((0.004, 0.05), depth=0.01,
                                                  boundary_spacing=0.005)
    assert (key, value) == ("calibration.elevation_bounds", [0.0, 0.01])
    assert "depth / 2 = 0.005 m" in allowed
    key, value, _ = settings.bounds_problem((0.004, 0.05), depth=0.1, boundary_spacing=0.03)
    assert (key, value) == ("calibration.spacing_bounds", [0.04, 0.08])   # 2 h_c = 0.06 m
    key, _, _ = settings.bounds_problem((0.004, 0.09), depth=0.1, boundary_spacing=0.005)
    assert key == "calibration.spacing_bounds"                            # s0 above high
    # a bound at e0 (the default high max(0.1 H, e0) at H = 0.08 m and e0 = 8 mm) holds the
    # cell's float32 e0, 0.008 rounded up by 4e-10 m; 1e-4 m above it does not
    at_e0 = Settings(target_n=0.02, elevation_bounds=(0.0, 0.008), spacing_bounds=(0.04, 0.08))
    assert float(np.float32(0.008)) > 0.008
    assert at_e0.bounds_problem((float(np.float32(0.008)), float(np.float32(0.05))), depth=0.08,
                                boundary_spacing=0.005) is None
    key, _, _ = at_e0.bounds_problem((0.0081, 0.05), depth=0.08, boundary_spacing=0.005)
    assert key == "calibration.elevation_bounds"
