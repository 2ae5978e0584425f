"""tools/make_cell.py: the shipped ACL is its output, every key of the wire contract has a rule, identities are pinned.

Rules are read back through zenoh's own config parser and judged as zenoh's access control judges them (a
message passes when a rule of its sender's or receiver's identity, for that direction and message kind, has a
key expression that includes the message's key). The real router enforcing them is in test_security.py and
test_security_netns.py.
"""

from __future__ import annotations

import json
import re
import stat
from pathlib import Path

import pytest
import zenoh

from tools import make_cell

from .conftest import ROOT
from .deploy_helpers import SHIPPED_CELL, ZENOH_DIR

SCHEMAS_README = ROOT / "schemas" / "README.md"
WRITES = ("put", "reply", "liveliness_token")  # the message kinds that carry a key's content to someone


class Acl:
    """A router config's access_control as zenoh parsed it, judged as zenoh does (a matching deny rule wins)."""

    def __init__(self, path: Path):
        acl = json.loads(zenoh.Config.from_file(str(path)).get_json("access_control"))
        assert acl["enabled"] and acl["default_permission"] == "deny"
        rules = {r["id"]: r for r in acl["rules"]}
        subjects = {s["id"]: (s.get("cert_common_names") or s.get("usernames")) for s in acl["subjects"]}
        self.by_identity: dict[str, list[dict]] = {}
        for p in acl["policies"]:
            for sid in p["subjects"]:
                for name in subjects[sid]:
                    self.by_identity.setdefault(name, []).extend(rules[r] for r in p["rules"])
    def allows(self, identity: str, flow: str, message: str, key: str) -> bool:
        k = zenoh.KeyExpr(key)
        matching = {r["permission"] for r in self.by_identity.get(identity, []) if flow in r["flows"]
                    and message in r["messages"] and any(zenoh.KeyExpr(e).includes(k) for e in r["key_exprs"])}
        return matching == {"allow"}

    def senders(self, message: str, key: str) -> set[str]:
        return {i for i in self.by_identity if self.allows(i, "ingress", message, key)}

    def receivers(self, message: str, key: str) -> set[str]:
        return {i for i in self.by_identity if self.allows(i, "egress", message, key)}


@pytest.fixture(scope="module")
def cell() -> make_cell.Cell:
    return make_cell.load_cell(SHIPPED_CELL)


@pytest.fixture(scope="module")
def acl() -> Acl:
    return Acl(ZENOH_DIR / "router-mtls-acl.json5")


def test_shipped_configs_are_the_generators_output(cell, tmp_path):
    """deploy/zenoh's ACL and client files are exactly what make_cell.py writes for deploy/zenoh/cell.toml."""
    assert make_cell.main([str(SHIPPED_CELL), "--configs-only", "--out", str(tmp_path)]) == 0
    for name in make_cell.shipped_files(cell):
        assert (tmp_path / name).read_text() == (ZENOH_DIR / name).read_text(), (
            f"deploy/zenoh/{name} differs from the generator's output: "
            "python tools/make_cell.py deploy/zenoh/cell.toml --configs-only --out deploy/zenoh")


def test_mtls_and_usrpwd_configs_have_the_same_rules():
    """The user/password router grants each user exactly what the mTLS router grants the same certificate CN."""
    a, b = Acl(ZENOH_DIR / "router-mtls-acl.json5"), Acl(ZENOH_DIR / "router-usrpwd-acl.json5")
    assert a.by_identity == b.by_identity


def contract_keys(cell: make_cell.Cell) -> dict[str, list[str]]:
    """Every key of the schemas/README.md key table -> its instances for the shipped cell's ids (one per device)."""
    text = SCHEMAS_README.read_text()
    table = text.split("## Key expressions", 1)[1].split("\n## ", 1)[0]
    ids = {"sensor_id": [d.id for d in cell.of("sensor")], "robot_id": [d.id for d in cell.of("robot")],
           "daemon_id": [d.id for d in cell.of("daemon")], "domain_id": [str(cell.ros2.domain_id)],
           "namespace": [cell.ros2.namespace]}
    out: dict[str, list[str]] = {}
    for row in table.splitlines():
        if not row.startswith("| `"):
            continue
        for template in re.findall(r"`([^`]+)`", row.split("|")[1]):
            expanded = [template]
            for alts in re.findall(r"\{([^}]+)\}", template):  # teleop/sensor/<id>/{depth,skeleton}: two keys
                expanded = [v.replace(f"{{{alts}}}", a.strip()) for v in expanded for a in alts.split(",")]
            for key in expanded:
                variants = [key]
                for name in set(re.findall(r"<(\w+)>", key)):
                    variants = [v.replace(f"<{name}>", i) for v in variants for i in ids.get(name, ["x"])]
                out[key] = variants
    assert len(out) >= 12, f"the key table of {SCHEMAS_README} was not found or is short: {list(out)}"
    return out


# What a receiver must be allowed to send in to get a key of each kind, and what its sender must declare.
ASKS = {"put": ("declare_subscriber",), "reply": ("query",),
        "liveliness_token": ("liveliness_query", "declare_liveliness_subscriber")}
DECLARES = {"put": None, "reply": "declare_queryable", "liveliness_token": None}


def flows(acl: Acl, key: str) -> list[tuple[str, str, str]]:
    """(message kind, sender, receiver) by which `key` can travel from one identity to another through the router."""
    out = []
    for m in WRITES:
        senders = {s for s in acl.senders(m, key) if DECLARES[m] is None or acl.allows(s, "ingress", DECLARES[m], key)}
        receivers = {r for r in acl.receivers(m, key) if any(acl.allows(r, "ingress", a, key) for a in ASKS[m])}
        out += [(m, s, r) for s in senders for r in receivers if r != s]
    return out


def test_every_contract_key_has_a_rule(cell, acl):
    """Each key in schemas/README.md can be sent by some identity and received by another: none is left closed."""
    # A key passes when it can travel for some device of the cell (truth: only for simulated sensors).
    missing = [key for key, variants in contract_keys(cell).items() if not any(flows(acl, v) for v in variants)]
    assert not missing, f"keys of schemas/README.md with no rule in the generated ACL (tools/make_cell.py): {missing}"


ZID = "8d3c4b2a1f0e9d8c7b6a5f4e3d2c1b0a"
JOINT_STATE = ("sensor_msgs::msg::dds_::JointState_/"
               "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e")


@pytest.mark.parametrize("key,message,sender", [
    ("teleop/sensor/kinect0/depth", "put", "sensor-kinect0"),
    ("teleop/sensor/kinect1/skeleton", "put", "sensor-kinect1"),
    ("teleop/sensor/sim0/truth", "put", "sensor-sim0"),
    ("teleop/robot/arm0/state", "put", "robot-arm0"),
    ("teleop/robot/arm0/joints", "put", "daemon-teleopd0"),
    ("teleop/robot/arm1/gripper", "put", "daemon-teleopd0"),
    ("teleop/sensor/kinect0/hand", "put", "daemon-teleopd0"),
    ("teleop/daemon/teleopd0/status", "put", "daemon-teleopd0"),
    ("teleop/daemon/teleopd0/status", "reply", "daemon-teleopd0"),
    ("teleop/robot/arm0/urdf", "reply", "daemon-teleopd0"),
    ("teleop/daemon/teleopd0", "liveliness_token", "daemon-teleopd0"),
    ("0/teleop/arm0/joint_commands/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e", "put", "daemon-teleopd0"),
    ("0/teleop/kinect0/gesture/std_msgs::msg::dds_::String_/RIHS01_df66", "put", "daemon-teleopd0"),
    ("0/teleop/arm0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e", "put", "robot-arm0"),
    # rmw_zenoh's tokens:
    # @ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]
    (f"@ros2_lv/0/{ZID}/0/0/NN/%/%teleop/teleopd", "liveliness_token", "daemon-teleopd0"),
    (f"@ros2_lv/0/{ZID}/0/3/MP/%/%teleop/teleopd/%teleop%arm0%joint_commands/{JOINT_STATE}/::,1:,:,:,,",
     "liveliness_token", "daemon-teleopd0"),
    (f"@ros2_lv/0/{ZID}/0/5/MP/%/%teleop/teleopd/%teleop%kinect1%gesture/std_msgs::msg::dds_::String_/RIHS01_df66/::,1:,:,:,,",
     "liveliness_token", "daemon-teleopd0"),
    (f"@ros2_lv/0/{ZID}/4/9/MP/%/%/arm0_driver/%teleop%arm0%joint_states/{JOINT_STATE}/::,10:,:,:,,",
     "liveliness_token", "robot-arm0"),
])
def test_each_key_has_exactly_its_owner_as_sender(acl, key, message, sender):
    """Only the device that owns a key may send it: kinect1 cannot speak for kinect0, arm0's host not for arm1."""
    assert acl.senders(message, key) == {sender}


@pytest.mark.parametrize("key", [
    f"@ros2_lv/0/{ZID}/0/3/MP/%/%/x/%teleop%arm0%joint_commands/{JOINT_STATE}/q",  # arm0's commands, from a ROS node
    f"@ros2_lv/0/{ZID}/0/3/MS/%/%teleop/teleopd/%teleop%arm0%joint_commands/{JOINT_STATE}/q",  # as the daemon's node
    f"@ros2_lv/1/{ZID}/0/0/NN/%/%teleop/teleopd",  # another ROS domain
])
def test_foreign_ros2_tokens_have_no_sender(acl, key):
    """Nobody may announce a publisher of arm0's commands but the daemon's own node, nor anything in another domain."""
    assert acl.senders("liveliness_token", key) == set()


def test_daemon_announces_only_its_own_node(acl):
    """The daemon's node tokens carry its configured node name; other programs' node names are theirs."""
    assert "daemon-teleopd0" not in acl.senders("liveliness_token", f"@ros2_lv/0/{ZID}/0/0/NN/%/%teleop/other")
    assert "robot-arm0" in acl.senders("liveliness_token", f"@ros2_lv/0/{ZID}/0/0/NN/%/%teleop/other")


def test_observers_publish_nothing(acl, cell):
    """Dashboards, Foxglove and recorders may subscribe and query, never put, reply or claim a publisher."""
    for o in cell.of("observer"):
        rules = acl.by_identity[o.identity]
        writes = {"put", "delete", "reply", "declare_queryable"}
        assert not [r for r in rules
                    if "ingress" in r["flows"] and writes & set(r["messages"]) and r["permission"] == "allow"]
        assert acl.allows(o.identity, "ingress", "declare_subscriber", "teleop/**")
        assert acl.allows(o.identity, "ingress", "query", "teleop/robot/arm0/urdf")
        publisher = "@ros2_lv/0/z/1/2/MP/%/%/n/%teleop%arm0%joint_commands/t/h/q"
        assert not acl.allows(o.identity, "ingress", "liveliness_token", publisher)


def test_daemon_reads_only_its_bindings(acl):
    """A daemon subscribes to its bindings' sensors and robots, not to other cells' devices."""
    d = "daemon-teleopd0"
    assert acl.allows(d, "egress", "put", "teleop/sensor/kinect1/depth")
    assert acl.allows(d, "egress", "put", "teleop/robot/arm0/state")
    assert not acl.allows(d, "egress", "put", "teleop/sensor/sim0/depth")
    assert not acl.allows(d, "ingress", "put", "teleop/sensor/kinect0/depth")


def write_cell_toml(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "cell.toml"
    p.write_text(body)
    return p


@pytest.mark.parametrize("body,error", [
    ('[[sensors]]\nid = "k0"\n[[robots]]\nid = "a0"\n'
     '[[daemons]]\nid = "d0"\nbindings = [{sensor = "k0", robot = "a0"}]\n'
     '[[daemons]]\nid = "d1"\nbindings = [{sensor = "k0", robot = "a0"}]\n', "commanded by daemons 'd0' and 'd1'"),
    ('[[robots]]\nid = "a0"\n[[daemons]]\nid = "d0"\nbindings = [{sensor = "k9", robot = "a0"}]\n',
     "both must be listed"),
    ('[[sensors]]\nid = "k/0"\n', "letters, digits"),
    ('[[sensors]]\nid = "k0"\n[[sensors]]\nid = "k0"\n', "listed twice"),
    ('[[daemons]]\nid = "d0"\n', "no bindings"),
    ('[ros2]\nenabled = true\n[[sensors]]\nid = "k-0"\n', "ROS 2 name"),
    ('[[sensors]]\nid = "k0"\ngeneraton = 2\n', "unknown key(s) generaton"),
    ('[[sensor]]\nid = "k0"\n', "unknown key(s) sensor"),
    ('[[sensors]]\nid = "k0"\n[[robots]]\nid = "a0"\n[[daemons]]\nid = "d0"\nbindings = [{sensor = "k0"}]\n',
     "a binding is"),
])
def test_bad_cell_descriptions_are_refused(tmp_path, body, error):
    """A description that would leave a device unpinned or two daemons on one arm is a clear error."""
    with pytest.raises(make_cell.CellError, match=re.escape(error)):
        make_cell.load_cell(write_cell_toml(tmp_path, body))


def test_rerun_keeps_and_rotate_replaces_one_identity(tmp_path):
    """A re-run keeps every key and password; --rotate IDENTITY replaces that identity's only."""
    out = tmp_path / "cell"
    assert make_cell.main([str(SHIPPED_CELL), "--out", str(out)]) == 0
    files = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert make_cell.main([str(SHIPPED_CELL), "--out", str(out)]) == 0
    assert {p: p.read_bytes() for p in files} == files
    assert make_cell.main([str(SHIPPED_CELL), "--out", str(out), "--rotate", "sensor-kinect0"]) == 0
    changed = {str(p.relative_to(out)) for p in files if p.read_bytes() != files[p]}
    assert changed == {"sensor-kinect0/certs/node.pem", "sensor-kinect0/certs/node.key",
                       "sensor-kinect0/client-usrpwd.json5", "router/credentials.txt"}, changed
    creds = dict(line.split(":", 1) for line in (out / "router" / "credentials.txt").read_text().splitlines())
    assert set(creds) == {d.identity for d in make_cell.load_cell(SHIPPED_CELL).devices}
    assert make_cell.main([str(SHIPPED_CELL), "--out", str(out), "--rotate", "nobody"]) == 2


def test_secrets_are_private_and_certificates_name_their_identity(tmp_path):
    """Keys, passwords and credentials are 0600; each node certificate's CN is its identity, signed by the cell CA."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    out = tmp_path / "cell"
    assert make_cell.main([str(SHIPPED_CELL), "--out", str(out)]) == 0
    secret = [out / "ca.key", out / "router" / "credentials.txt", *out.rglob("*.key"),
              *out.rglob("client-usrpwd.json5")]
    for p in secret:
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    ca = x509.load_pem_x509_certificate((out / "ca.pem").read_bytes())
    cert = x509.load_pem_x509_certificate((out / "robot-arm0" / "certs" / "node.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "robot-arm0"
    cert.verify_directly_issued_by(ca)
    router = x509.load_pem_x509_certificate((out / "router" / "certs" / "router.pem").read_bytes())
    sans = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "router.cell3.lan" in sans.get_values_for_type(x509.DNSName)


def test_the_ros2_keys_teleopd_writes_pass_for_their_owner_only(acl, cell):
    """The keys and tokens teleopd.ros2 writes for the shipped cell's bindings: only the daemon may send them."""
    names = pytest.importorskip("teleopd.ros2.names", reason="teleopd.ros2 is not in this build")
    from teleopd.ros2.messages import ROS_TYPES

    ros2, daemon = cell.ros2, cell.of("daemon")[0]
    zid = "8d3c4b2a1f0e9d8c7b6a5f4e3d2c1b0a"
    node = names.liveliness_node(ros2.domain_id, zid, 0, ros2.namespace, daemon.ros2_node)
    assert acl.senders("liveliness_token", node) == {daemon.identity}
    topics = ([(leaf, r) for _, r in daemon.bindings for leaf in ("joint_commands", "joint_trajectory", "gripper")]
              + [("gesture", s) for s, _ in daemon.bindings])
    for n, (leaf, ident) in enumerate(topics):
        topic = names.Topic(names.topic_name(ros2.namespace, ident, leaf), ROS_TYPES[leaf])
        assert acl.senders("put", topic.rmw_key(ros2.domain_id)) == {daemon.identity}, topic
        token = names.liveliness_publisher(ros2.domain_id, zid, 0, n + 1, ros2.namespace, daemon.ros2_node, topic)
        assert acl.senders("liveliness_token", token) == {daemon.identity}, token
    for _, robot in daemon.bindings:
        measured = names.joint_states_keyexpr(ros2.domain_id, ros2.namespace, robot, ros2.mode)
        assert acl.allows(daemon.identity, "ingress", "declare_subscriber", measured), measured


def test_bridge_mode_keys_pass_for_their_owner_only(tmp_path):
    """Bridge mode: the plain topic keys teleopd.ros2 writes are the daemon's, joint_states the robot host's."""
    names = pytest.importorskip("teleopd.ros2.names", reason="teleopd.ros2 is not in this build")
    from teleopd.ros2.messages import ROS_TYPES

    toml = SHIPPED_CELL.read_text().replace('mode = "rmw_zenoh"', 'mode = "bridge"').replace(
        'namespace = "teleop"', 'namespace = "ros/cell3"')
    cell = make_cell.load_cell(write_cell_toml(tmp_path, toml))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "router.json5").write_text(make_cell.render_router(cell, "mtls"))
    acl = Acl(tmp_path / "out" / "router.json5")
    topic = names.Topic(names.topic_name("ros/cell3", "arm0", "joint_commands"), ROS_TYPES["joint_commands"])
    assert topic.bridge_key() == "ros/cell3/arm0/joint_commands"
    assert acl.senders("put", topic.bridge_key()) == {"daemon-teleopd0"}
    measured = names.joint_states_keyexpr(0, "ros/cell3", "arm0", "bridge")
    assert acl.senders("put", measured) == {"robot-arm0"}
    assert acl.allows("daemon-teleopd0", "ingress", "declare_subscriber", measured)
    assert not acl.allows("daemon-teleopd0", "ingress", "liveliness_token", "@ros2_lv/0/z/0/0/NN/%/%ros%cell3/teleopd")


def test_bridge_namespace_under_the_prefix_is_refused(tmp_path):
    """Bridge-mode topic keys under the teleop prefix would mix CDR into teleop/**: refused, as the daemon does."""
    toml = SHIPPED_CELL.read_text().replace('mode = "rmw_zenoh"', 'mode = "bridge"')
    with pytest.raises(make_cell.CellError, match="under prefix"):
        make_cell.load_cell(write_cell_toml(tmp_path, toml))


@pytest.mark.parametrize("mode,namespace", [("rmw_zenoh", "teleop"), ("rmw_zenoh", ""), ("rmw_zenoh", "site/cell3"),
                                            ("bridge", "ros"), ("bridge", "")])
def test_every_ros2_variant_renders_a_config_zenoh_accepts(tmp_path, mode, namespace):
    """Each [ros2] mode and namespace shape yields router configs zenoh parses, with the daemon's topics pinned."""
    toml = SHIPPED_CELL.read_text().replace('mode = "rmw_zenoh"', f'mode = "{mode}"').replace(
        'namespace = "teleop"', f'namespace = "{namespace}"')
    cell = make_cell.load_cell(write_cell_toml(tmp_path, toml))
    for auth in ("mtls", "usrpwd"):
        (tmp_path / f"{auth}.json5").write_text(make_cell.render_router(cell, auth))
        acl = Acl(tmp_path / f"{auth}.json5")
        topic = "/".join(p for p in (namespace, "arm0", "joint_commands") if p)
        key = topic if mode == "bridge" else f"0/{topic}/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e"
        assert acl.senders("put", key) == {"daemon-teleopd0"}, key
