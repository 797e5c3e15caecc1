"""The generator's config files are strict: unknown keys, missing keys and wrong types
are refused naming the file and the key path; the built-in files load; the values that
once had a contradicting default in code resolve to the files' values."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from uwpose.cli import main
from uwpose.synth import build
from uwpose.synth.settings import (
    ConfigError,
    available,
    conf_dir,
    load_scenario,
    load_scene,
    load_water,
    read_yaml,
    resolve,
    scene_spec,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def conf(tmp_path: Path, monkeypatch) -> Path:
    """An editable copy of conf/, used through UWPOSE_CONFIG_DIR."""
    copy = tmp_path / "conf"
    shutil.copytree(ROOT / "conf", copy)
    monkeypatch.setenv("UWPOSE_CONFIG_DIR", str(copy))
    return copy


def _edit(path: Path, change) -> None:
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


# ----------------------------------------------------------------------------- scenarios


@pytest.mark.parametrize(
    ("section", "known"),
    [
        ("sensor", "exposure, exposure_percentile, exposure_target, shot_noise, read_noise"),
        ("camera", "hfov_deg, rate_hz, start_time_s, pass_gap_s"),
        ("rig", "baseline_m, lamp_gain, lamps"),
        ("png", "compression, filter, strategy"),
        ("preview", "frames_per_pass, tile_width, waters"),
        ("render", "subsample"),
        ("splits", "train, val, test, unexplored"),
        ("pose_topic", "rate_hz, offset_s, margin_s, jitter_s"),
        ("tracking_noise", "position_m, rotation_deg"),
        ("trajectory", "kind, region, lane_axis, heading_deg"),
        ("trajectory.wobble", "position_m, angle_deg, band_hz"),
        ("trajectory.passes.val", "lanes, lane_offset, layers"),
    ],
)
def test_a_typo_in_a_scenario_section_names_the_file_key_and_known_keys(
    conf: Path, section: str, known: str
) -> None:
    path = conf / "scenarios" / "tank1.yaml"

    def typo(data: dict) -> None:
        node = data
        for key in section.split("."):
            node = node.setdefault(key, {})
        node["shot_nosie"] = 1.0

    _edit(path, typo)
    with pytest.raises(ConfigError) as err:
        load_scenario("tank1")
    assert str(err.value).startswith(f"{path}: {section}.shot_nosie: unknown key (known: {known}")


def test_a_typo_at_the_top_level_and_in_a_lamp_is_refused(conf: Path) -> None:
    path = conf / "scenarios" / "simulator.yaml"
    _edit(path, lambda d: d.update(jpeg_qualty=80))
    with pytest.raises(ConfigError, match=r"simulator\.yaml: jpeg_qualty: unknown key \(known: "):
        load_scenario("simulator")
    lamp = {"position": [0, 0, 0], "axis": [0, 0, 1], "intensity": [1, 1, 1], "exponant": 3}
    _edit(path, lambda d: (d.pop("jpeg_qualty"), d.update(rig={"lamps": [lamp]})))
    with pytest.raises(ConfigError) as err:
        load_scenario("simulator")
    assert str(err.value) == (
        f"{path}: rig.lamps[0].exponant: unknown key (known: position, axis, intensity, exponent)"
    )


def test_a_typo_in_the_base_names_the_base_file(conf: Path) -> None:
    base = conf / "scenarios" / "_base.yaml"
    _edit(base, lambda d: d["sensor"].update(read_nosie=0.1))
    with pytest.raises(ConfigError, match=r"_base\.yaml: sensor\.read_nosie: unknown key"):
        load_scenario("tank2")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["trajectory"]["passes"]["val"].update(turns="two"),
            "trajectory.passes.val.turns: expected a number, got 'two'",
        ),
        (lambda d: d.update(frames=1.5), "frames: expected an integer, got 1.5"),
        (lambda d: d.update(format="bag"), "format: expected one of 'rosbag', 'euroc', got 'bag'"),
        (
            lambda d: d["trajectory"].update(kind="circle"),
            "trajectory.kind: expected one of 'spiral', 'lawnmower', 'sweeps', got 'circle'",
        ),
        (
            lambda d: d["trajectory"]["passes"]["val"].update(clockwise="yes"),
            "trajectory.passes.val.clockwise: expected true or false, got 'yes'",
        ),
        (
            lambda d: d.update(camera={"hfov_deg": [80]}),
            "camera.hfov_deg: expected a number, got [80]",
        ),
        (
            lambda d: d["trajectory"].update(radii=[1.0]),
            "trajectory.radii: expected a list of 2 (a number), got [1.0]",
        ),
        (
            lambda d: d["trajectory"]["passes"].pop("unexplored"),
            "trajectory.passes: expected the passes train, val, test, unexplored, got train, val, "
            "test",
        ),
        (lambda d: d.pop("scene"), "scene: missing (a string)"),
    ],
)
def test_a_wrong_type_or_missing_key_is_refused(conf: Path, change, message: str) -> None:
    path = conf / "scenarios" / "simulator.yaml"
    _edit(path, change)
    with pytest.raises(ConfigError) as err:
        load_scenario("simulator")
    assert str(err.value) == f"{path}: {message}"


def test_a_user_scenario_file_is_checked_the_same_way(tmp_path: Path, capsys) -> None:
    mine = tmp_path / "my_tank.yaml"
    shutil.copy(ROOT / "conf" / "scenarios" / "tank1.yaml", mine)  # inherits the built-in _base
    settings = resolve(str(mine))
    assert settings.scenario == "my_tank"
    assert settings.spec == resolve("tank1").spec
    mine.write_text(mine.read_text() + "sensor: {shot_nosie: 1.0e-4}\n")
    out = tmp_path / "rec"
    assert main(["generate", str(mine), "--out", str(out), "--frames", "40", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        f"uwpose generate: error: {mine}: sensor.shot_nosie: unknown key (known: "
    )
    assert err.count("\n") == 1 and not out.exists()


def test_a_missing_user_scenario_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nothere\.yaml: no such scenario file"):
        load_scenario(str(tmp_path / "nothere.yaml"))


# ----------------------------------------------------------------------------- scenes, water


@pytest.mark.parametrize(
    ("path", "where"),
    [
        (("texels_per_metre",), "texels_per_metre"),
        (("lighting", "ambient", "colour"), "lighting.ambient.colour"),
        (("objects", 1, "radius"), "objects[1].radius"),
        (("objects", 1, "texture", "base"), "objects[1].texture.base"),
        (("objects", 0, "faces", "floor", "caustics"), "objects[0].faces.floor.caustics"),
        (
            ("objects", 0, "faces", "floor", "texture", "layers", 1, "tile"),
            "objects[0].faces.floor.texture.layers[1].tile",
        ),
        (("markers", 0, "size"), "markers[0].size"),
    ],
)
def test_a_typo_in_a_scene_section_names_the_key_path(path: tuple, where: str) -> None:
    data = read_yaml(conf_dir("scenes") / "tank.yaml")
    node = data
    for key in path[:-1]:
        node = node[key]
    node[f"{path[-1]}x"] = node[path[-1]]
    with pytest.raises(ConfigError) as err:
        scene_spec(data, "tank.yaml")
    message = str(err.value)
    assert message.startswith(f"tank.yaml: {where}x: unknown key (known: ")
    assert f" {path[-1]}," in message or f" {path[-1]})" in message


def test_scene_errors_give_the_full_key_path() -> None:
    data = read_yaml(conf_dir("scenes") / "pipe.yaml")
    data["objects"][1]["texture"]["layers"][2]["perod"] = 0.5
    with pytest.raises(ConfigError) as err:
        scene_spec(data, "pipe.yaml")
    assert str(err.value).startswith(
        "pipe.yaml: objects[1].texture.layers[2].perod: unknown key (known: kind, axis, period"
    )
    data = read_yaml(conf_dir("scenes") / "pipe.yaml")
    data["objects"][0]["texture"]["layers"][0]["kind"] = "plaid"
    with pytest.raises(
        ConfigError, match=r"objects\[0\]\.texture\.layers\[0\]\.kind: expected one"
    ):
        scene_spec(data, "pipe.yaml")
    data = read_yaml(conf_dir("scenes") / "pipe.yaml")
    data["objects"][1]["height"] = "tall"
    with pytest.raises(ConfigError, match=r"objects\[1\]\.height: expected a number, got 'tall'"):
        scene_spec(data, "pipe.yaml")
    data = read_yaml(conf_dir("scenes") / "tank.yaml")
    data["objects"][0]["faces"]["roof"] = {"emission": 0.5}
    with pytest.raises(ConfigError) as err:
        scene_spec(data, "tank.yaml")
    assert str(err.value).startswith(
        "tank.yaml: objects[0].faces.roof: unknown key (known: wall_xneg, wall_xpos, "
    )


def test_a_water_preset_typo_or_wrong_type_is_refused(conf: Path) -> None:
    path = conf / "water" / "coastal.yaml"
    _edit(path, lambda d: d.update(particles_per_m=5))
    with pytest.raises(ConfigError) as err:
        load_water("coastal")
    assert str(err.value).startswith(f"{path}: particles_per_m: unknown key (known: name, ")
    _edit(path, lambda d: (d.pop("particles_per_m"), d.update(g="forward")))
    with pytest.raises(ConfigError, match=r"coastal\.yaml: g: expected a number, got 'forward'"):
        load_water("coastal")


# ----------------------------------------------------------------------------- built-ins


def test_every_built_in_scenario_scene_and_water_loads() -> None:
    assert available("scenarios") == ["simulator", "tank1", "tank2"]
    for name in available("scenarios"):
        load_scenario(name)
    for name in available("scenes"):
        assert load_scene(name)[0].objects
    assert set(available("water")) == {"clear", "ib", "coastal", "turbid", "very_turbid"}
    for name in available("water"):
        assert load_water(name).name == name


@pytest.mark.parametrize("scenario", ["simulator", "tank1", "tank2"])
def test_values_whose_old_code_default_disagreed_resolve_to_the_files(scenario: str) -> None:
    """The old code defaults (lamp exponent 2, PNG filter adaptive and strategy default,
    exposure target 0.85, water g 0.8, top speed 0.3 m/s...) never applied to the
    built-in scenarios: the files set these keys, and the files' values are used."""
    settings = resolve(scenario, frames=40, size="64x48")
    spec = settings.spec
    lamps = build.make_lamps(settings)
    assert [lamp.exponent for lamp in lamps] == [3, 3]
    assert (spec.png.filter, spec.png.strategy, spec.png.compression) == ("sub", "huffman_only", 1)
    assert spec.sensor.exposure_target == 0.75
    assert settings.water.g == 0.85 and settings.water.name == "clear"
    speed = {"simulator": 0.6, "tank1": 0.4, "tank2": 0.4}[scenario]
    assert spec.trajectory.max_speed_mps == speed
    assert spec.trajectory.wobble.band_hz == {"simulator": (0.02, 0.2)}.get(scenario, (0.03, 0.3))
    if scenario == "tank2":
        assert spec.trajectory.transit_fraction == 0.12
    assert build.make_sensor(settings).knee == 0.8


def test_scene_defaults_come_from_the_scene_base_file() -> None:
    """A key a scene object or layer leaves out takes conf/scenes/_base.yaml's value."""
    spec, _ = load_scene("pipe")
    pipe = next(o for o in spec.objects if o.name == "pipe")
    noise = pipe.texture.layers[4]
    assert (noise.kind, noise.octaves, noise.scale) == ("noise", 3, 0.06)
    stripes = pipe.texture.layers[1]
    assert (stripes.kind, stripes.warp, stripes.random_phase, stripes.width) == (
        "stripes",
        0.0,
        True,
        0.03,
    )
    flange = next(o for o in spec.objects if o.name == "flange_1")
    assert flange.axis == (0.0, 0.0, 1.0) and flange.caps is True
    tank, _ = load_scene("tank")
    assert tank.objects[0].faces.wall_xpos.caustics is False
    assert tank.objects[0].faces.floor.caustics is True


def test_a_user_scenario_may_inherit_a_built_in_one(tmp_path: Path) -> None:
    mine = tmp_path / "faster.yaml"
    mine.write_text("inherit: tank1\ncamera: {rate_hz: 15}\n")
    data, spec = load_scenario(str(mine))
    tank1 = resolve("tank1").spec
    assert spec.camera.rate_hz == 15 and spec.camera.hfov_deg == tank1.camera.hfov_deg
    assert spec.trajectory == tank1.trajectory and "inherit" not in data
    mine.write_text("inherit: tank9\n")
    with pytest.raises(ConfigError, match=r"faster\.yaml: inherit: unknown base scenario 'tank9'"):
        load_scenario(str(mine))
