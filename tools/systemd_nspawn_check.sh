#!/bin/sh
# Runs deploy/teleopd.service under a real systemd: a Debian 12 container booted with systemd-nspawn.
# Checks READY (active only after READY=1), a watchdog restart of a stalled daemon, the sandbox as seen from
# inside the service, reload and stop. Needs root, systemd-container and debootstrap; shares the host network.
#
#   sudo sh tools/systemd_nspawn_check.sh [ROOTFS]     (default /var/tmp/teleopd-ct; kept for the next run)
#
# The container runs this checkout's packages: the checkout is bind-mounted read-only at the same path and
# /opt/teleopd/venv/bin/teleopd is a wrapper that adds the checkout venv's site-packages to the container's
# Debian Python 3.11 (the venv's interpreter may live under /root, which ProtectHome= hides).
set -eu
ROOT=$(cd "$(dirname "$0")/.." && pwd)
CT=${1:-/var/tmp/teleopd-ct}
SITE=$(echo "$ROOT"/.venv/lib/python3.*/site-packages)
run() { nsenter -t "$INIT" -a "$@"; }

[ -x "$CT/usr/lib/systemd/systemd" ] || debootstrap --variant=minbase \
    --include=systemd,systemd-sysv,dbus,python3,procps,iproute2,libgomp1 bookworm "$CT" http://deb.debian.org/debian
# libgomp1: the OpenMP runtime Pinocchio's wheel links against and minbase leaves out (a rootfs made without it).
chroot "$CT" dpkg -s libgomp1 > /dev/null 2>&1 || chroot "$CT" apt-get install -y --no-install-recommends libgomp1
mkdir -p "$CT/opt/teleopd/venv/bin" "$CT/etc/teleopd" "$CT$ROOT"
cat > "$CT/opt/teleopd/venv/bin/teleopd" <<EOF
#!/usr/bin/python3
import site, sys
site.addsitedir("$SITE")
sys.path.insert(0, "$ROOT")  # the venv's editable install is an import hook; its recognition process needs a path
from teleopd.cli import main
sys.exit(main())
EOF
chmod 755 "$CT/opt/teleopd/venv/bin/teleopd"
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
printf '[zenoh]\nlisten = ["tcp/127.0.0.1:%s"]\n' "$PORT" > "$CT/etc/teleopd/teleopd.toml"
cp "$ROOT/deploy/teleopd.service" "$CT/etc/systemd/system/teleopd.service"
chroot "$CT" systemctl enable teleopd.service
chroot "$CT" systemctl mask console-getty.service

# --keep-unit --register=no: the host has no systemd/D-Bus of its own. CAP_IPC_LOCK: without it nspawn's own
# seccomp filter refuses the @memlock calls Zenoh's shared-memory transport makes (zenoh.open fails with
# "Unable to create POSIX shm segment: OS error 1"), a limit of the container, not of the unit.
systemd-nspawn -D "$CT" --boot --register=no --keep-unit --capability=CAP_IPC_LOCK --bind-ro="$ROOT" \
    --console=passive --machine=teleopd-ct > /tmp/teleopd-nspawn.log 2>&1 &
NSPAWN=$!
trap 'kill $NSPAWN 2>/dev/null || true' EXIT
for _ in $(seq 60); do
    INIT=$(pgrep -n -x systemd || true)
    [ -n "$INIT" ] && run systemctl is-active --quiet teleopd && break
    sleep 2
done
echo "== READY: the unit turned active once the daemon sent READY=1"
run journalctl -b -u teleopd -o short-precise --no-pager | grep -E "Starting|ready:|Started"
run systemctl show teleopd -p ActiveState -p StatusText -p NRestarts

echo "== sandbox, seen from the service"
PID=$(pgrep -f "/opt/teleopd/venv/bin/teleopd run" | head -1)
grep -E "^(Uid|CapEff|CapBnd|NoNewPrivs|Seccomp):" /proc/"$PID"/status
U=$(awk '/^Uid/{print $2}' /proc/"$PID"/status)
nsenter -t "$PID" -m -S "$U" -G "$U" sh -c 'for f in /etc/teleopd/teleopd.toml /opt/teleopd/x /usr/x /var/lib/x /tmp/x /var/cache/teleopd/x; do
    (echo >> $f) 2>/dev/null && echo "writable: $f" || echo "read-only: $f"; done; rm -f /tmp/x /var/cache/teleopd/x'
run systemd-analyze security teleopd --no-pager | tail -1

echo "== the recognition process: a child of the daemon, in the unit's cgroup"
# The daemon's own child: other teleopd daemons on the host have recognition processes too.
for _ in $(seq 30); do pgrep -P "$PID" -f "teleopd.recognition" > /dev/null && break; sleep 1; done
CHILD=$(pgrep -P "$PID" -f "teleopd.recognition" | head -1)
echo "daemon $PID, recognition process $CHILD (parent $(awk '{print $4}' /proc/"$CHILD"/stat))"
grep -h "" /proc/"$PID"/cgroup /proc/"$CHILD"/cgroup

echo "== watchdog: the daemon stopped (SIGSTOP) for longer than WatchdogSec"
kill -STOP "$PID"
sleep 25
run journalctl -b -u teleopd -o short-precise --no-pager | grep -E "Watchdog timeout|SIGABRT|restart counter|ready:" | tail -4
run systemctl show teleopd -p ActiveState -p NRestarts

echo "== reload and stop"
sed -i 's/^\[zenoh\]/status_period_s = 2.0\n[zenoh]/' "$CT/etc/teleopd/teleopd.toml"
run systemctl reload teleopd
sleep 5
run systemctl stop teleopd
run journalctl -b -u teleopd -o short-precise --no-pager | grep -E "reload:|stopping|Deactivated" | tail -4
# pgrep inside the container's PID namespace: its processes only.
run pgrep -fa "teleopd.recognition" && echo "a recognition process outlived the unit" || echo "no recognition process left"
