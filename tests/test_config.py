import copy

import pytest
import yaml

from pneu import config
from pneu.errors import ConfigError


def _write(tmp_path, data):
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.fixture
def raw():
    return yaml.safe_load(open(config.default_path()))


def test_default_config_is_the_thesis_rig(cfg):
    g = cfg.geometry
    assert (g.base_radius_mm, g.platform_radius_mm, g.rod_length_mm) == (734.0, 61.0, 746.0)
    assert (g.guide_angle_deg, g.platform_offset_deg) == (38.0, 15.68)
    assert g.azimuths_deg == [0.0, 120.0, 240.0]
    assert cfg.cylinders.bore_mm == 25.0 and cfg.cylinders.stroke_mm == 500.0
    assert cfg.cylinders.stroke_origin_mm == -250.0
    assert cfg.pneumatics.supply_bar_abs == 7.013
    assert cfg.masses.moving_mass_kg == 0.732
    assert cfg.daq.pressure_channels == [[0, 1], [2, 3], [4, 5]]
    assert cfg.valves.centre_v == 5.0


def test_typo_key_is_named_with_suggestion(tmp_path, raw):
    raw["geometry"]["rod_lenght_mm"] = raw["geometry"].pop("rod_length_mm")
    with pytest.raises(ConfigError) as e:
        config.load(_write(tmp_path, raw))
    msg = str(e.value)
    assert "geometry.rod_lenght_mm: unknown key" in msg and "rod_length_mm" in msg and "rig.yaml" in msg


def test_wrong_type_is_named(tmp_path, raw):
    raw["cylinders"]["bore_mm"] = "25 mm"
    with pytest.raises(ConfigError, match=r"cylinders\.bore_mm: expected a number"):
        config.load(_write(tmp_path, raw))


def test_missing_value_is_named(tmp_path, raw):
    del raw["pneumatics"]["supply_bar_abs"]
    with pytest.raises(ConfigError, match=r"pneumatics\.supply_bar_abs: missing value"):
        config.load(_write(tmp_path, raw))


@pytest.mark.parametrize("section,key,value,pattern", [
    ("geometry", "rod_length_mm", -746.0, r"geometry\.rod_length_mm: must be > 0"),
    ("cylinders", "stroke_origin_mm", 100.0, r"cylinders\.stroke_origin_mm: must lie on the stroke"),
    ("cylinders", "stroke_origin_mm", -600.0, r"cylinders\.stroke_origin_mm: must lie on the stroke"),
    ("limits", "soft_max_y_mm", 600.0, r"limits\.soft_max_y_mm: exceeds"),
    ("valves", "centre_v", 11.0, r"valves\.centre_v"),
    ("daq", "valve_channels", [0, 0, 1], r"daq\.valve_channels: a channel is used twice"),
    ("daq", "pci1720_address", "slot3", r"daq\.pci1720_address"),
    ("sensors", "encoder_counts_increase_downward", "yes", r"expected true or false"),
    ("geometry", "azimuths_deg", [0.0, 120.0], r"geometry\.azimuths_deg: expected 3 items"),
])
def test_impossible_values_are_refused(tmp_path, raw, section, key, value, pattern):
    bad = copy.deepcopy(raw)
    bad[section][key] = value
    with pytest.raises(ConfigError, match=pattern):
        config.load(_write(tmp_path, bad))


def test_unknown_section_and_missing_file(tmp_path, raw):
    raw["valvez"] = {}
    with pytest.raises(ConfigError, match=r"valvez: unknown section"):
        config.load(_write(tmp_path, raw))
    with pytest.raises(ConfigError, match="not found"):
        config.load(tmp_path / "nope.yaml")


def test_yaml_syntax_error_names_line(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text("rig:\n  name: [unclosed\n")
    with pytest.raises(ConfigError, match=r"line \d+"):
        config.load(p)


def test_overrides_are_revalidated(cfg):
    c2 = cfg.with_overrides({"bed": {"z_mm": -280.0}})
    assert c2.bed.z_mm == -280.0 and cfg.bed.z_mm == -300.0
    with pytest.raises(ConfigError):
        cfg.with_overrides({"bed": {"z_mm": "low"}})


def test_cli_reports_config_error_in_one_line(tmp_path, raw):
    import subprocess
    import sys
    raw["geometry"]["rod_length_mm"] = "long"
    p = _write(tmp_path, raw)
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "--config", str(p), "verify-kinematics"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "geometry.rod_length_mm" in r.stderr and "Traceback" not in r.stderr


def test_the_suite_tests_the_repository_rig_whatever_the_environment_says(cfg, tmp_path):
    """`PNEU_CONFIG=/some/other/rig.yaml make test` (or an installed /etc/pneu/rig.yaml) must not swap the rig
    under the tests: the session fixture, config.default() and a pneud subprocess all see config/rig.yaml."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo_cfg = Path(__file__).resolve().parents[1] / "config" / "rig.yaml"
    assert Path(cfg.path).resolve() == repo_cfg
    assert config.default_path().resolve() == repo_cfg
    out = subprocess.run([sys.executable, "-c", "from pneu import config; print(config.default_path())"],
                         capture_output=True, text=True, check=True, env=dict(os.environ))
    assert Path(out.stdout.strip()).resolve() == repo_cfg


@pytest.mark.parametrize("old, new", [
    ("homing_speed_mm_s", "homing.speed_mm_s"), ("park_height_mm", "homing.park_height_mm"),
    ("pause_ramp_s", "motion.pause_ramp_s"), ("pressure_stuck_ticks", "safety.pressure_stuck_ticks"),
    ("encoder_jump_mm", "safety.encoder_jump_mm"),
])
def test_a_key_in_its_old_place_names_the_new_one(tmp_path, raw, old, new):
    """A configuration written for the one-section layout (every key under ``daemon``) stops with one line
    naming where the key lives now, before any complaint about the sections it lacks."""
    section, key = new.split(".")
    raw["daemon"][old] = raw[section].pop(key)
    del raw[section]
    with pytest.raises(ConfigError) as e:
        config.load(_write(tmp_path, raw))
    assert str(e.value) == f"{tmp_path / 'rig.yaml'}: daemon.{old}: moved to {new}"


def test_a_removed_key_says_what_replaced_it(tmp_path, raw):
    raw["daemon"]["frozen_time_s"] = 0.15
    with pytest.raises(ConfigError, match=r"daemon\.frozen_time_s: removed \(.*safety\.frozen_breakaway_n"):
        config.load(_write(tmp_path, raw))
    del raw["daemon"]["frozen_time_s"]
    # the frozen-encoder rules a stuck piston false-tripped, and the envelope thresholds now from the noise
    for key, says in (("frozen_open_ticks", r"safety\.frozen_breakaway_n"),
                      ("model_residual_bar", r"safety\.pressure_noise_bar and safety\.noise_k"),
                      ("frozen_delay_ticks", r"valves\.line_delay_max_s, valves\.bandwidth_hz")):
        raw["safety"][key] = 1
        with pytest.raises(ConfigError, match=rf"safety\.{key}: removed \(.*{says}"):
            config.load(_write(tmp_path, raw))
        del raw["safety"][key]
    raw["control"]["observer_hz"] = 20.0
    with pytest.raises(ConfigError, match=r"control\.observer_hz: removed \(the controller options observer, eso"):
        config.load(_write(tmp_path, raw))


def test_the_sections_by_concern_are_strict_too(tmp_path, raw):
    raw["safety"]["supply_drop_tick"] = 5
    with pytest.raises(ConfigError, match=r"safety\.supply_drop_tick: unknown key \(did you mean 'supply_drop_ticks'\?\)"):
        config.load(_write(tmp_path, raw))
    assert set(config.SCHEMA["daemon"]).isdisjoint(config.MOVED_FROM_DAEMON)
    assert len(config.SCHEMA["daemon"]) == 15  # transport, access, scheduling, watchdog


def test_binary_config_is_one_line_not_a_traceback(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_bytes(b"daemon:\n  \x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(ConfigError, match=r"rig.yaml: not a text YAML file \(byte 10 is not UTF-8\)"):
        config.load(path)
