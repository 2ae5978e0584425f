"""`teleopd router`: an in-process Zenoh router; routers join cells; multicast scouting stays off."""

from __future__ import annotations

import json
import time

import pytest

from teleopd.router import router_config

from .conftest import free_port, wait_for
from .deploy_helpers import RouterProcess, local_config, open_node


def test_config_defaults_and_overrides(tmp_path):
    """The router's config: defaults, the shipped file under command-line endpoints, scouting always off."""
    conf = router_config()
    assert json.loads(conf.get_json("mode")) == "router"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7447"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    # The shipped file, with the command line on top; scouting stays off even if a file turned it on.
    shipped = local_config("router.json5", tmp_path, endpoint="tcp/127.0.0.1:7447")
    shipped.write_text(shipped.read_text().replace("multicast: { enabled: false }", "multicast: { enabled: true }"))
    conf = router_config(str(shipped), listen=["tcp/127.0.0.1:1234"], connect=["tcp/127.0.0.1:4321"])
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:4321"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 3000


@pytest.mark.slow
def test_two_cells_joined_by_their_routers(tmp_path):
    """Each cell's nodes connect only to their own router; the routers connect; a site view sees both."""
    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    router_a = RouterProcess(tmp_path, local_config("router.json5", tmp_path, endpoint=a))
    (tmp_path / "b").mkdir()
    router_b = RouterProcess(tmp_path / "b", local_config("router.json5", tmp_path / "b", endpoint=b), extra=["-e", a])
    sessions = []
    try:
        router_a.wait_ready()
        router_b.wait_ready()
        cell3, cell4 = open_node(connect=a), open_node(connect=b)
        sessions += [cell3, cell4]
        seen: list[str] = []
        sub = cell4.declare_subscriber("site1/*/teleop/**", lambda s: seen.append(str(s.key_expr)))
        key3, key4 = "site1/cell3/teleop/daemon/cell3/status", "site1/cell4/teleop/daemon/cell4/status"

        def published_and_seen() -> bool:
            cell3.put(key3, b"x")
            cell4.put(key4, b"x")
            time.sleep(0.1)
            return key3 in seen and key4 in seen

        wait_for(published_and_seen, what="both cells' keys at a node of cell 4")
        sub.undeclare()
    finally:
        for s in sessions:
            s.close()
        router_b.stop()
        router_a.stop()
