#!/usr/bin/env bash
# A test certificate authority and the router's certificate, for the team's
# TLS links. Not for production: the CA key sits next to the certificates.
#
#   deploy/secure/make-certs.sh [OUT_DIR] [NAME ...]
#
# OUT_DIR defaults to ./certs next to this script. Each NAME (a host name or
# an IP address) goes into the router certificate's subjectAltName, which
# clients check against the address they connect to (localhost and
# 127.0.0.1 are always in).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/certs}"
shift || true
mkdir -p "$out"
cd "$out"

san="DNS:localhost,IP:127.0.0.1"
for n in "$@"; do
  if [[ "$n" =~ ^[0-9.]+$ || "$n" == *:* ]]; then san="$san,IP:$n"; else san="$san,DNS:$n"; fi
done

openssl req -x509 -newkey rsa:2048 -nodes -days 30 -subj "/CN=camon test CA" \
  -keyout ca-key.pem -out ca.pem 2>/dev/null
openssl req -newkey rsa:2048 -nodes -subj "/CN=camon-router" \
  -keyout router-key.pem -out router.csr 2>/dev/null
printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n' \
  "$san" > router.ext
openssl x509 -req -in router.csr -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days 30 \
  -extfile router.ext -out router.pem 2>/dev/null
rm -f router.csr router.ext ca.srl
chmod 600 ./*-key.pem
echo "wrote $out: ca.pem (give it to every host), router.pem and router-key.pem (the router's only); SAN $san"
