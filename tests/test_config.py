"""In-process tests of ``sphks.config``: defaults, error messages, overrides, reference."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import pytest

from sphks.config import GEOMETRY_KEYS, SCHEMA, ConfigError, apply_override, reference_markdown, validate

CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "validation"

FALLING_BLOCK = {
    "case": {"geometry": "falling_block", "dimension": 2, "spacing": 0.01},
    "geometry": {"width": 0.4, "block_width": 0.1, "block_height": 0.1, "drop_height": 0.3},
    "model": {"viscosity": "artificial", "wall": "lennard_jones"},
    "physics": {"alpha": 0.05, "wall_strength": 10.0, "wall_p1": 4.0, "wall_p2": 2.0},
    "run": {"end_time": 0.6, "output": "falling_block.h5"},
}


def with_value(section: str, key: str, value, base=FALLING_BLOCK) -> dict:
    raw = copy.deepcopy(base)
    raw.setdefault(section, {})[key] = value
    return raw


def assert_config_error(raw: dict, key: str, value, *, mentions: tuple[str, ...] = ()) -> ConfigError:
    """``validate(raw)`` raises a ConfigError naming ``key`` and ``value`` (in its message too)."""
    with pytest.raises(ConfigError) as info:
        validate(raw)
    err = info.value
    message = str(err)
    assert err.key == key, message
    assert err.value == value, message
    assert type(err.value) is type(value), message
    assert message.startswith(f"{key} = {value!r}"), message
    assert "\n" not in message
    for text in mentions:
        assert text in message, message
    return err


def test_base_config_is_valid():
    cfg = validate(copy.deepcopy(FALLING_BLOCK))
    assert cfg["model"]["wall"] == "lennard_jones"
    assert cfg["geometry"]["block_width"] == 0.1


def test_validate_fills_defaults():
    raw = {"case": {"geometry": "periodic_box"}, "run": {"end_time": 2, "steps_per_chunk": 7}}
    cfg = validate(raw)
    assert set(cfg) == set(SCHEMA) | {"geometry"}
    for section, keys in SCHEMA.items():
        assert set(cfg[section]) == set(keys), section
    assert set(cfg["geometry"]) == set(GEOMETRY_KEYS["periodic_box"])
    # Given values are kept (numbers as float, integers as int) ...
    assert cfg["run"]["end_time"] == 2.0 and isinstance(cfg["run"]["end_time"], float)
    assert cfg["run"]["steps_per_chunk"] == 7 and isinstance(cfg["run"]["steps_per_chunk"], int)
    assert cfg["case"]["geometry"] == "periodic_box"
    # ... and everything else takes the schema's default.
    for section, keys in list(SCHEMA.items()) + [("geometry", GEOMETRY_KEYS["periodic_box"])]:
        for name, key in keys.items():
            if (section, name) in {("run", "end_time"), ("run", "steps_per_chunk"),
                                   ("case", "geometry")}:
                continue
            assert cfg[section][name] == key.default, f"{section}.{name}"
    assert cfg["case"]["spacing"] == 0.02
    assert cfg["case"]["dtype"] == "float32"
    assert cfg["model"]["wall"] == "no_slip"
    assert cfg["run"]["cfl"] == 0.2
    assert cfg["physics"]["gravity"] is None
    assert cfg["geometry"]["side"] == 0.2
    # validate does not mutate its input.
    assert raw == {"case": {"geometry": "periodic_box"}, "run": {"end_time": 2, "steps_per_chunk": 7}}


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_configs_validate(path):
    raw = tomllib.loads(path.read_text())
    cfg = validate(raw)
    for section, keys in raw.items():  # every given value survives validation
        for name, value in keys.items():
            assert cfg[section][name] == value, f"{section}.{name}"


def test_unknown_section():
    raw = copy.deepcopy(FALLING_BLOCK)
    raw["solver"] = {"order": 2}
    err = assert_config_error(raw, "<section>", "solver",
                              mentions=("unknown section", "[physics]"))
    assert "did you mean" not in str(err) and "order" not in str(err)


def test_misspelled_section_is_named_with_the_one_it_resembles():
    raw = copy.deepcopy(FALLING_BLOCK)
    raw["geomtry"] = raw.pop("geometry")
    err = assert_config_error(raw, "<section>", "geomtry",
                              mentions=("unknown section (did you mean [geometry]?)",))
    assert str(err).endswith("allowed: [atlas], [calibration], [case], [geometry], [model], "
                             "[physics], [run], [sweep]")


def test_unknown_key():
    raw = with_value("physics", "viscosity_typo", 0.1)
    assert_config_error(raw, "physics.viscosity_typo", 0.1,
                        mentions=("unknown key", "kinematic_viscosity"))


def test_unknown_geometry_key():
    raw = with_value("geometry", "side", 0.2)  # a periodic_box key, not a falling_block one
    assert_config_error(raw, "geometry.side", 0.2, mentions=("unknown key", "block_width"))


def test_wrong_type_string_for_spacing():
    assert_config_error(with_value("case", "spacing", "0.01"), "case.spacing", "0.01",
                        mentions=("expected a number",))


def test_bool_is_not_a_number():
    assert_config_error(with_value("case", "spacing", True), "case.spacing", True,
                        mentions=("expected a number",))


def test_negative_spacing():
    assert_config_error(with_value("case", "spacing", -0.01), "case.spacing", -0.01,
                        mentions=("> 0",))


@pytest.mark.parametrize("value", [0.0, math.inf, math.nan])
def test_spacing_must_be_finite_positive(value):
    with pytest.raises(ConfigError) as info:
        validate(with_value("case", "spacing", value))
    assert info.value.key == "case.spacing"
    assert str(info.value).startswith(f"case.spacing = {value!r}")


def test_cfl_above_one():
    assert_config_error(with_value("run", "cfl", 1.5), "run.cfl", 1.5, mentions=("(0.0, 1.0]",))


def test_cfl_of_exactly_one_is_allowed():
    assert validate(with_value("run", "cfl", 1.0))["run"]["cfl"] == 1.0


def test_unknown_wall_model():
    assert_config_error(with_value("model", "wall", "rubber"), "model.wall", "rubber",
                        mentions=("'lennard_jones'", "'monaghan_kos'", "'no_slip'"))


@pytest.mark.parametrize("p1, p2", [(2.0, 4.0), (3.0, 3.0)])
def test_wall_p1_must_exceed_p2(p1, p2):
    raw = copy.deepcopy(FALLING_BLOCK)
    raw["physics"].update(wall_p1=p1, wall_p2=p2)
    assert_config_error(raw, "physics.wall_p1", p1, mentions=("physics.wall_p2", repr(p2)))


@pytest.mark.parametrize("gravity", [[0.0, 0.0, -9.81], [-9.81]])
def test_gravity_component_count(gravity):
    assert_config_error(with_value("physics", "gravity", gravity), "physics.gravity", gravity,
                        mentions=("expected 2 components",))


def test_gravity_with_right_count_is_accepted():
    cfg = validate(with_value("physics", "gravity", [0.0, -1.0]))
    assert cfg["physics"]["gravity"] == [0.0, -1.0]


def test_falling_block_wider_than_tank():
    assert_config_error(with_value("geometry", "block_width", 0.5), "geometry.block_width", 0.5,
                        mentions=("outside the domain",))


def test_falling_block_3d_wider_than_tank_breadth():
    """In 3D the block is block_width square in x and y, so it must fit the breadth too.

    With width = 0.4 m, breadth = 0.2 m and block_width = 0.3 m, the block passes the
    x check (0.3 < 0.4 - 4 dx) but reaches 0.05 m beyond both side walls in y.
    """
    raw = copy.deepcopy(FALLING_BLOCK)
    raw["case"].update(dimension=3, spacing=0.02)
    raw["geometry"].update(width=0.4, breadth=0.2, block_width=0.3)
    with pytest.raises(ConfigError) as info:
        validate(raw)
    err = info.value
    assert err.key in ("geometry.block_width", "geometry.breadth"), str(err)
    assert repr(err.value) in str(err)
    assert "\n" not in str(err)


def test_missing_geometry():
    raw = copy.deepcopy(FALLING_BLOCK)
    del raw["case"]["geometry"]
    assert_config_error(raw, "case.geometry", None, mentions=("required", "'falling_block'"))


def test_missing_case_section():
    assert_config_error({"run": {"end_time": 1.0}}, "case.geometry", None, mentions=("required",))


def test_unknown_geometry_name():
    assert_config_error(with_value("case", "geometry", "wave_flume"), "case.geometry", "wave_flume",
                        mentions=("'periodic_box'",))


def test_section_must_be_a_table():
    raw = copy.deepcopy(FALLING_BLOCK)
    raw["run"] = 3
    assert_config_error(raw, "run", 3, mentions=("table",))


def test_apply_override_parses_toml_values():
    raw = copy.deepcopy(FALLING_BLOCK)
    apply_override(raw, "run.end_time=0.5")
    apply_override(raw, "model.wall=lennard_jones")
    apply_override(raw, "run.steps_per_chunk=25")
    apply_override(raw, "model.wall_viscous=true")
    apply_override(raw, "physics.gravity=[0.0, -1.0]")
    apply_override(raw, 'run.output="a b.h5"')
    apply_override(raw, "geometry.drop_height = 0.25")
    assert raw["run"]["end_time"] == 0.5 and type(raw["run"]["end_time"]) is float
    assert raw["model"]["wall"] == "lennard_jones" and type(raw["model"]["wall"]) is str
    assert raw["run"]["steps_per_chunk"] == 25 and type(raw["run"]["steps_per_chunk"]) is int
    assert raw["model"]["wall_viscous"] is True
    assert raw["physics"]["gravity"] == [0.0, -1.0]
    assert raw["run"]["output"] == "a b.h5"
    assert raw["geometry"]["drop_height"] == 0.25
    cfg = validate(raw)
    assert cfg["run"]["end_time"] == 0.5
    assert cfg["geometry"]["drop_height"] == 0.25


def test_apply_override_creates_missing_section():
    raw = {"case": {"geometry": "periodic_box"}}
    apply_override(raw, "run.end_time=0.5")
    assert raw["run"] == {"end_time": 0.5}


@pytest.mark.parametrize("item", ["run.end_time", "end_time=0.5"])
def test_apply_override_bad_syntax(item):
    with pytest.raises(ConfigError) as info:
        apply_override({}, item)
    assert info.value.key == "--set"
    assert info.value.value == item
    assert repr(item) in str(info.value)


def test_override_of_bad_value_is_caught_by_validate():
    raw = copy.deepcopy(FALLING_BLOCK)
    apply_override(raw, "run.cfl=2")
    assert_config_error(raw, "run.cfl", 2)


def test_reference_markdown_mentions_every_key():
    md = reference_markdown()
    blocks: dict[str, list[str]] = {}
    current = None
    for line in md.splitlines():
        if line.startswith("**["):
            current = line
            blocks[current] = []
        elif current is not None:
            blocks[current].append(line)
    for section, keys in SCHEMA.items():
        header = f"**[{section}]**"
        assert header in blocks, header
        rows = blocks[header]
        for name, key in keys.items():
            matching = [row for row in rows if row.startswith(f"| `{name}` |")]
            assert len(matching) == 1, f"{section}.{name}"
            assert key.doc in matching[0], f"{section}.{name}"
            assert key.allowed in matching[0], f"{section}.{name}"
    for geometry, keys in GEOMETRY_KEYS.items():
        header = f'**[geometry]** for `geometry = "{geometry}"`'
        assert header in blocks, header
        for name in keys:
            assert any(row.startswith(f"| `{name}` |") for row in blocks[header]), (geometry, name)


def test_layer_mean_mixing_length_needs_a_bed():
    raw = {"case": {"geometry": "periodic_box"},
           "model": {"turbulence": "mixing_length", "mixing_length_strain": "layer"}}
    assert_config_error(raw, "model.mixing_length_strain", "layer", mentions=("particle",))
    raw["model"]["mixing_length_strain"] = "particle"
    assert validate(raw)["model"]["mixing_length_strain"] == "particle"


def test_unknown_mixing_length_strain():
    assert_config_error(with_value("model", "mixing_length_strain", "mean"),
                        "model.mixing_length_strain", "mean", mentions=("'layer'",))
