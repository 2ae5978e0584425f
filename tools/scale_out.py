"""Scaling out: N sensor streams into M daemons through a site router, each daemon host in its own network namespace.

    [this process: N sensors, 1 consumer] --veth-- [router ns: teleopd router] --veth-- [daemon ns 0: client]
                                                                               --veth-- [daemon ns 1: client] ...

Every sample crosses the router (no IP routing between the namespaces), as on a site network where the
router is the only meeting point. Daemon i serves the streams i, i+M, i+2M, ... (bindings kinect<k> -> arm<k>).
For each N the topology is built fresh; the report gives delivered commands per second, the share of frames
answered, and the latency from the sensor's put to the JointCommand arriving back at the consumer (CLOCK_MONOTONIC
is shared by every namespace of one kernel). On one 2-core machine the daemons share the cores, so the figures
are the capacity of the whole site on this machine, not of M machines.

    .venv/bin/python tools/scale_out.py --daemons 2 --streams 2,4,8 [--seconds 8] [--gestures-off] [--json F]  # root
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import harness
import numpy as np

from teleopd import loopback

ROUTER_PORT = 7447


def sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True)


class Site:
    """A router namespace with one /30 veth link to this process's namespace and one to each daemon namespace."""

    def __init__(self, daemons: int):
        tag = f"tso{os.getpid() % 10000}"
        self.router_ns = f"{tag}r"
        self.daemon_ns = [f"{tag}d{i}" for i in range(daemons)]
        for ns in (self.router_ns, *self.daemon_ns):
            sh("ip", "netns", "add", ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        self.edge_if = f"{tag}e"
        sh("ip", "link", "add", self.edge_if, "type", "veth", "peer", "name", f"{tag}re", "netns", self.router_ns)
        self._link(None, self.edge_if, f"{tag}re", 0)
        self.router_ip = {"edge": "10.232.0.2"}
        for i, ns in enumerate(self.daemon_ns, start=1):
            host_if, router_if = f"{tag}h{i}", f"{tag}r{i}"
            sh("ip", "link", "add", host_if, "netns", ns, "type", "veth", "peer", "name", router_if,
               "netns", self.router_ns)
            self._link(ns, host_if, router_if, i)
            self.router_ip[ns] = f"10.232.{i}.2"

    def _link(self, ns: str | None, host_if: str, router_if: str, subnet: int) -> None:
        host = ["ip"] if ns is None else ["ip", "-n", ns]
        sh(*host, "addr", "add", f"10.232.{subnet}.1/30", "dev", host_if)
        sh(*host, "link", "set", host_if, "up")
        sh("ip", "-n", self.router_ns, "addr", "add", f"10.232.{subnet}.2/30", "dev", router_if)
        sh("ip", "-n", self.router_ns, "link", "set", router_if, "up")

    def endpoint(self, where: str) -> str:
        return f"tcp/{self.router_ip[where]}:{ROUTER_PORT}"

    def close(self) -> None:
        subprocess.run(["ip", "link", "del", self.edge_if], capture_output=True)
        for ns in (self.router_ns, *self.daemon_ns):  # deleting a namespace deletes its veth ends
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def daemon_toml(daemon_id: str, endpoint: str, streams: list[int], extra: str) -> str:
    return (f'daemon_id = "{daemon_id}"\n[zenoh]\nmode = "client"\nconnect = ["{endpoint}"]\n\n'
            + "".join(harness.binding_toml(f"kinect{k}", f"arm{k}", extra) for k in streams))


def measure(n_streams: int, n_daemons: int, seconds: float, warmup: float, extra: str, workdir: Path) -> dict:
    """One fresh site: N streams over M daemons; latency, delivery and CPU per daemon."""
    site = Site(n_daemons)
    procs: list[loopback.Child] = []
    try:
        router = loopback.Child(["router", "-l", f"tcp/0.0.0.0:{ROUTER_PORT}"], workdir / "router.log",
                                netns=site.router_ns)
        procs.append(router)
        deadline = time.monotonic() + 60
        while "router ready" not in router.log.read_text():  # clients in client mode give up if it is not there yet
            if not router.alive() or time.monotonic() > deadline:
                raise RuntimeError(f"router did not start:\n{router.tail()}")
            time.sleep(0.1)
        daemons = []
        for i, ns in enumerate(site.daemon_ns):
            streams = list(range(i, n_streams, n_daemons))
            toml = daemon_toml(f"teleopd{i}", site.endpoint(ns), streams, extra)
            d = loopback.DaemonProcess(workdir, toml, listen=False, netns=ns, name=f"daemon{i}",
                                       env={"OMP_NUM_THREADS": "1"})
            procs.append(d)
            daemons.append(d)
        sensor_sess = loopback.open_session(connect=site.endpoint("edge"), mode="client")
        consumer_sess = loopback.open_session(connect=site.endpoint("edge"), mode="client")
        try:
            for i, d in enumerate(daemons):
                d.wait_ready(consumer_sess, daemon_id=f"teleopd{i}", timeout=180)
            time.sleep(2.0)  # every daemon's subscriptions reach the router
            streams = [harness.Stream(f"kinect{k}", phase=k * 0.7) for k in range(n_streams)]
            sensor = harness.Sensor(sensor_sess, streams)
            consumer = harness.Consumer(consumer_sess)
            next_seq = sensor.run(warmup, 1)
            time.sleep(0.5)
            sensor.sent.clear()
            cpu0 = [harness.cpu_seconds(d.proc.pid) for d in daemons]
            t0 = time.monotonic()
            sensor.run(seconds, next_seq)
            wall = time.monotonic() - t0
            cpu = [harness.cpu_seconds(d.proc.pid) - c for d, c in zip(daemons, cpu0)]
            time.sleep(0.5)
            ms, missing = harness.latencies_ms(sensor.sent, consumer.first)
            sensor.close()
            consumer.close()
        finally:
            sensor_sess.close()
            consumer_sess.close()
    finally:
        for p in reversed(procs):
            p.stop()
        site.close()
    sent = len(sensor.sent)
    return {"streams": n_streams, "daemons": n_daemons, "seconds": round(wall, 2), "frames_sent": sent,
            "commands_per_s": round((sent - missing) / wall, 1), "delivered": (sent - missing) / sent if sent else 0.0,
            "latency_ms": harness.summary(ms), "daemon_cpu_per_s": [round(c / wall, 3) for c in cpu]}


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--daemons", type=int, default=2, help="daemon hosts (namespaces) behind the router")
    parser.add_argument("--streams", default="2,4,8", help="comma-separated stream counts, one fresh site each")
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--warmup", type=float, default=3.0)
    parser.add_argument("--gestures-off", action="store_true", help="[bindings.gesture] enabled = false")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    if os.geteuid() != 0:
        parser.error("needs root: it creates network namespaces and veth links")
    extra = "[bindings.gesture]\nenabled = false\n" if args.gestures_off else ""
    results = []
    with tempfile.TemporaryDirectory(prefix="teleopd-scale-") as tmp:
        for n in (int(x) for x in args.streams.split(",")):
            r = measure(n, args.daemons, args.seconds, args.warmup, extra, Path(tmp))
            lat = r["latency_ms"]
            print(f"{n:3d} streams / {args.daemons} daemons: {r['commands_per_s']:7.1f} commands/s, "
                  f"delivered {r['delivered']:.1%}, latency p50 {lat['p50']:.2f} ms p99 {lat['p99']:.2f} ms, "
                  f"daemon CPU {r['daemon_cpu_per_s']} s/s", flush=True)
            results.append(r)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end; "
          f"latencies median {np.median([r['latency_ms']['p50'] for r in results]):.2f} ms over the runs")
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results, "gestures_off": args.gestures_off}, indent=2))
    return results


if __name__ == "__main__":
    main()
