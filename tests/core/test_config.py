from __future__ import annotations

from dataclasses import dataclass

import pytest

from rdbev_data.config import (
    GridSpec,
    LabelConfig,
    SyncConfig,
    _coerce,  # the section reader every rig section goes through
    default_rig,
    format_res,
    load_rig,
    rig_from_dict,
    rig_to_dict,
    rig_to_toml,
)
from rdbev_data.errors import ConfigError, RdbevError


def test_default_rig_is_reference_setup() -> None:
    rig = default_rig()
    assert rig.radar.cube_shape == (2, 8, 200, 128, 2)
    assert rig.radar.hfov_deg == 64.0
    assert rig.radar.frame_rate_hz == 18.0
    assert rig.lidar.frame_rate_hz == 10.0
    assert rig.radar.chirp_tx[0] == (0,)
    assert len(rig.radar.chirp_tx[1]) > 1


def test_toml_round_trip(tmp_path) -> None:
    rig = default_rig()
    path = tmp_path / "rig.toml"
    path.write_text(rig_to_toml(rig))
    assert load_rig(path) == rig
    assert rig_from_dict(rig_to_dict(rig)) == rig


def test_partial_rig_keeps_defaults(tmp_path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text("[radar]\nx_m = 2.5\nudp_ports = [5000]\n[labels]\nground_z_m = -1.4\n")
    rig = load_rig(path)
    assert rig.radar.x_m == 2.5
    assert rig.radar.udp_ports == (5000,)
    assert rig.labels.ground_z_m == -1.4
    assert rig.lidar == default_rig().lidar


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[radar]\nbogus = 1\n", r"unknown key\(s\) 'bogus' in \[radar\]"),
        ("[rader]\n", r"unknown section\(s\) 'rader'"),
        ("[radar]\nx_m = 'far'\n", r"radar.x_m = 'far' must be a number"),
        ("[radar]\nn_rx = 1.5\n", r"radar.n_rx = 1.5 must be an integer"),
        ("[radar]\nhfov_deg = 0\n", r"radar.hfov_deg = 0.0 is invalid"),
        ("[radar]\nn_rx = 4\n", r"radar.rx_positions_m"),
        ("[radar]\nchirp_tx = [[0], [9]]\n", r"radar.chirp_tx"),
        ("[labels]\nground = 'magic'\n", r"labels.ground = 'magic'"),
        ("not toml ===", r"not valid TOML"),
    ],
)
def test_bad_rig_files(tmp_path, text: str, match: str) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_rig(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, RdbevError)


def test_missing_rig_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="rig file not found"):
        load_rig(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("res", "shape", "key"),
    [(0.5, (120, 152), "0.5"), (0.4, (150, 190), "0.4"), (0.35, (172, 218), "0.35")],
)
def test_grid_shapes(res: float, shape: tuple[int, int], key: str) -> None:
    grid = GridSpec(res_m=res)
    assert grid.shape == shape
    assert grid.key == key
    assert grid.height * res >= 60.0 - 1e-9


def test_format_res() -> None:
    assert format_res(1) == "1.0"
    assert format_res(0.25) == "0.25"


def test_sync_default_offset_is_half_radar_period() -> None:
    assert SyncConfig().max_offset_ns(default_rig().radar) == round(1e9 / 18 / 2)
    assert SyncConfig(max_offset_ms=10).max_offset_ns(default_rig().radar) == 10_000_000
    with pytest.raises(ConfigError, match="sync.anchor"):
        SyncConfig(anchor="camera")


def test_label_config_validation() -> None:
    with pytest.raises(ConfigError, match="labels.bin_deg"):
        LabelConfig(bin_deg=0)


@dataclass(frozen=True)
class _Section:
    """Fields whose names and defaults say nothing of their types."""

    speeds: tuple[int, ...] = ()
    names_ports: tuple[str, ...] = ()
    limit: float | None = None
    pairs: tuple[tuple[int, ...], ...] = ()
    on: bool = False


def test_field_types_come_from_type_hints() -> None:
    got = _coerce(
        _Section,
        "s",
        {"speeds": [1, 2], "names_ports": ["a"], "limit": 2, "pairs": [[0], [1, 2]], "on": True},
    )
    assert got == _Section((1, 2), ("a",), 2.0, ((0,), (1, 2)), True)
    assert isinstance(got.limit, float)
    for data, match in [
        ({"speeds": [1.5]}, r"s\.speeds\[0\] = 1\.5 must be an integer"),
        ({"names_ports": [55555]}, r"s\.names_ports\[0\] = 55555 must be a string"),
        ({"limit": "far"}, r"s\.limit = 'far' must be a number"),
        ({"pairs": [3]}, r"s\.pairs\[0\] = 3 must be a list"),
        ({"on": 1}, r"s\.on = 1 must be true or false"),
        ({"speed": [1]}, r"unknown key\(s\) 'speed' in \[s\]"),
    ]:
        with pytest.raises(ConfigError, match=match):
            _coerce(_Section, "s", data)


def test_every_rig_field_reads_back_from_toml() -> None:
    rig = rig_from_dict(
        {
            "radar": {"udp_ports": [55555], "topics": ["/r"], "rx_gain": [1, 2, 1, 1, 1, 1, 1, 1]},
            "lidar": {"topics": ["/l"]},
        }
    )
    assert rig.radar.udp_ports == (55555,) and rig.radar.topics == ("/r",)
    assert rig.radar.rx_gain == (1.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    assert all(isinstance(g, float) for g in rig.radar.rx_gain)
    assert rig_from_dict(rig_to_dict(rig)) == rig
