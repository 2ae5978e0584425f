#!/bin/sh
# Make a private CA and one certificate per role for Zenoh TLS / mutual TLS (deploy/zenoh/*.json5).
#
#   deploy/zenoh/make-certs.sh OUTDIR ROUTER_SAN [ROUTER_SAN...]
#   e.g. deploy/zenoh/make-certs.sh /etc/teleopd/zenoh/certs DNS:router.cell3.lan IP:192.168.10.2
#
# Writes OUTDIR/ca.pem (the trust root every node is given), OUTDIR/ca.key (keep it OFF the cell: it mints
# identities), and OUTDIR/<role>.pem + <role>.key for the roles router, daemon, sensor, dashboard and robot
# (the robot driver). Install on each host ca.pem plus its own pair renamed node.pem + node.key (the client
# configs expect those names). router-mtls-acl.json5 matches the certificate common names (CN = role name).
# Certificates last 825 days; re-run with the same OUTDIR to renew (the CA is reused when present).
set -eu
[ $# -ge 2 ] || { echo "usage: $0 OUTDIR ROUTER_SAN [ROUTER_SAN...]  (SAN like DNS:host or IP:10.0.0.2)" >&2; exit 2; }
out=$1; shift
san=$(printf '%s,' "$@"); san=${san%,}
mkdir -p "$out"; umask 077
if [ ! -f "$out/ca.key" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 3650 \
    -subj "/CN=teleopd cell CA" -keyout "$out/ca.key" -out "$out/ca.pem" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi
for role in router daemon sensor dashboard robot; do
  ext="$out/$role.ext"
  if [ "$role" = router ]; then
    printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\n' "$san" > "$ext"
  else
    # Peers in mTLS present their certificate as clients; the role name doubles as a SAN for peer listening.
    printf 'subjectAltName=DNS:%s\nextendedKeyUsage=clientAuth,serverAuth\n' "$role" > "$ext"
  fi
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n' >> "$ext"
  # Zenoh (rustls) wants a PKCS#8 key; openssl genpkey writes one.
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$role.key" 2>/dev/null
  openssl req -new -key "$out/$role.key" -subj "/CN=$role" -out "$out/$role.csr" 2>/dev/null
  openssl x509 -req -in "$out/$role.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
    -days 825 -sha256 -extfile "$ext" -out "$out/$role.pem" 2>/dev/null
  rm -f "$out/$role.csr" "$ext"
done
rm -f "$out/ca.srl"
chmod 0644 "$out"/*.pem
echo "certificates in $out: ca.pem and router/daemon/sensor/dashboard/robot .pem/.key"
