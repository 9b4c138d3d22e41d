"""Channel configs: bad roughness and slope values are clear errors naming the key."""

import copy
import tomllib
from pathlib import Path

import pytest

from sphks.cli import main
from sphks.config import ConfigError, validate

STUDY = Path(__file__).parent.parent / "configs" / "study"
BASE = tomllib.loads((STUDY / "R1_S001.toml").read_text())


def with_geometry(**changes):
    raw = copy.deepcopy(BASE)
    raw["geometry"].update(changes)
    return raw


@pytest.mark.parametrize("changes, key", [
    (dict(roughness="custom", roughness_elevation=-0.01, roughness_spacing=0.08),
     "geometry.roughness_elevation"),
    (dict(roughness="custom", roughness_elevation=0.5, roughness_spacing=0.08),
     "geometry.roughness_elevation"),
    (dict(roughness="custom", roughness_elevation=0.01, roughness_spacing=0.005),
     "geometry.roughness_spacing"),
    (dict(roughness="custom", roughness_elevation=0.01, roughness_spacing=0.09),
     "geometry.roughness_spacing"),
    (dict(roughness="custom", roughness_elevation=0.01), "geometry.roughness_spacing"),
    (dict(roughness="R7"), "geometry.roughness"),
    (dict(roughness="R1", roughness_spacing=0.08), "geometry.roughness_spacing"),
    (dict(slope=0.0), "geometry.slope"),
    (dict(slope=-0.01), "geometry.slope"),
    (dict(slope=1.0), "geometry.slope"),
])
def test_bad_channel_values_name_their_key(changes, key):
    with pytest.raises(ConfigError) as info:
        validate(with_geometry(**changes))
    assert info.value.key == key
    assert key in str(info.value)


def test_every_study_config_is_valid():
    names = sorted(p.name for p in STUDY.glob("*.toml"))
    assert len(names) == 16  # smooth + R1-R4 at three slopes, and the 3D geometry
    for path in STUDY.glob("*.toml"):
        validate(tomllib.loads(path.read_text()))


def test_cli_exits_2_on_a_bad_slope(tmp_path, capsys):
    out = tmp_path / "x.h5"
    code = main(["run", str(STUDY / "R1_S001.toml"), "--set", "geometry.slope=1.5",
                 "-o", str(out), "--quiet"])
    assert code == 2
    assert "geometry.slope = 1.5" in capsys.readouterr().err
    assert not out.exists() and not Path(str(out) + ".partial").exists()
