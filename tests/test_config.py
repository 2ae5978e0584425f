"""Typed config: the reference file is valid, and a bad key is reported by name."""

from pathlib import Path

import pytest

from teleopd import config
from teleopd.cli import main

REFERENCE = Path(__file__).resolve().parents[1] / "deploy" / "teleopd.toml"


def test_reference_config_is_valid_and_binds_kinect0_to_arm0():
    cfg = config.load(REFERENCE)
    assert [(b.sensor_id, b.robot_id) for b in cfg.bindings] == [("kinect0", "arm0")]
    assert cfg.zenoh.multicast_scouting is False


def test_reference_config_matches_defaults():
    assert config.load(REFERENCE) == config.Config()


@pytest.mark.parametrize("text, message", [
    ("bogus = 1", "bogus: unknown key"),
    ("[zenoh]\nmode = 'star'", "zenoh.mode: 'star' is not one of"),
    ("[[bindings]]\n[bindings.hand]\ncrop_k = 'big'", "bindings[0].hand.crop_k: expected a number"),
    ("[[bindings]]\n[bindings.safety]\nhold_after_ms = -1.0", "bindings[0].safety.hold_after_ms: must be > 0"),
    ("[[bindings]]\nsensor_id = 'a/b'", "bindings[0].sensor_id"),
    ("[[bindings]]\n[[bindings]]", "bindings[1].sensor_id: 'kinect0' is bound twice"),
    ("[[bindings]]\n[bindings.gesture]\nactions = { stop = 'explode' }", "bindings[0].gesture.actions.stop"),
    ("status_period_s = [", "not valid TOML"),
])
def test_bad_config_names_the_key(tmp_path, text, message, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(config.ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        config.load(path)
    assert main(["check-config", str(path)]) == 1
    assert message.split(":")[0] in capsys.readouterr().err


def test_check_config_ok(capsys):
    assert main(["check-config", str(REFERENCE)]) == 0
    assert "kinect0->arm0" in capsys.readouterr().out


def test_old_gesture_bindings_key_is_read_as_actions():
    """A config written with the old `gesture.bindings` name still loads, as `gesture.actions`."""
    loaded = config.from_dict({"bindings": [{"gesture": {"bindings": {"stop": "toggle_mode"}}}]})
    assert loaded.bindings[0].gesture.actions == {"stop": "toggle_mode"}


def test_old_gesture_frame_step_is_read_as_a_sampling_rate():
    """`gesture.frame_step = 2` (every 2nd frame at 30 fps) loads as `gesture.sample_hz = 15`."""
    loaded = config.from_dict({"bindings": [{"gesture": {"frame_step": 2}}]})
    assert loaded.bindings[0].gesture.sample_hz == 15.0
