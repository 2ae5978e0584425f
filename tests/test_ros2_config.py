"""The [ros2] config section: defaults, checks naming the bad key, and `teleopd check-config`."""

from __future__ import annotations

import subprocess
import sys

import pytest

from teleopd.config import ConfigError, Ros2Config, from_dict


def test_defaults():
    """Off, domain 0, namespace teleop, rmw_zenoh's wire format."""
    assert from_dict({}).ros2 == Ros2Config(enabled=False, domain_id=0, namespace="teleop", mode="rmw_zenoh",
                                            node_name="teleopd")


@pytest.mark.parametrize(("ros2", "bindings", "message"), [
    ({"domain_id": 233}, None, "ros2.domain_id: must be in 0..232"),
    ({"namespace": "tele-op"}, None, "ros2.namespace: 'tele-op' must be ROS name tokens"),
    ({"namespace": "cell/x3"}, None, None),
    ({"namespace": "cell/3x"}, None, "ros2.namespace"),
    ({"node_name": "9d"}, None, "ros2.node_name"),
    ({"mode": "dds"}, None, "ros2.mode: 'dds' is not one of"),
    ({"enabled": True}, [{"robot_id": "arm-0"}], r"bindings\[0\].robot_id: 'arm-0' is not a ROS name token"),
    ({"enabled": True, "mode": "bridge"}, None, "under zenoh.prefix 'teleop'"),
    ({"enabled": True, "mode": "bridge", "namespace": "ros"}, None, None),
    ({"enabled": True, "mode": "bridge", "namespace": ""}, [{"robot_id": "teleop"}], "under zenoh.prefix"),
])
def test_checks_name_the_bad_key(ros2, bindings, message):
    """A bad value is a ConfigError naming its key; good ones load."""
    data = {"ros2": ros2, **({"bindings": bindings} if bindings else {})}
    if message is None:
        assert from_dict(data).ros2.namespace == ros2["namespace"]
    else:
        with pytest.raises(ConfigError, match=message):
            from_dict(data)


def test_check_config_accepts_the_section(tmp_path):
    """`teleopd check-config` passes a file with [ros2] enabled and fails one with a bad domain."""
    good = tmp_path / "good.toml"
    good.write_text('[ros2]\nenabled = true\ndomain_id = 7\nnamespace = "cell3"\nmode = "rmw_zenoh"\n')
    bad = tmp_path / "bad.toml"
    bad.write_text("[ros2]\ndomain_id = -1\n")
    ok = subprocess.run([sys.executable, "-m", "teleopd", "check-config", str(good)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    fail = subprocess.run([sys.executable, "-m", "teleopd", "check-config", str(bad)], capture_output=True, text=True)
    assert fail.returncode == 1 and "ros2.domain_id" in fail.stderr
