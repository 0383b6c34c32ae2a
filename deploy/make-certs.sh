#!/usr/bin/env bash
# Make a private CA, a router certificate and one client certificate per name, for zuav's TLS configs.
# Usage: deploy/make-certs.sh DIR [CLIENT_NAME ...]    (default clients: agents observer)
# The router certificate is for localhost / 127.0.0.1: re-issue it with your host names for real hosts.
set -euo pipefail
dir=${1:?usage: make-certs.sh DIR [CLIENT_NAME ...]}
shift || true
clients=("$@")
[ ${#clients[@]} -gt 0 ] || clients=(agents observer)
mkdir -p "$dir"
cd "$dir"
openssl req -x509 -newkey rsa:2048 -nodes -days 3650 -subj "/CN=zuav-ca" -keyout ca.key -out ca.pem 2>/dev/null
issue() {  # name, extensions
  openssl req -newkey rsa:2048 -nodes -subj "/CN=$1" -keyout "$1.key" -out "$1.csr" 2>/dev/null
  printf '%s\n' "$2" > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 3650 -out "$1.pem" \
    -extfile "$1.ext" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
issue router "subjectAltName=DNS:localhost,IP:127.0.0.1
extendedKeyUsage=serverAuth"
for c in "${clients[@]}"; do
  issue "$c" "extendedKeyUsage=clientAuth"
done
echo "certificates in $PWD: ca.pem, router.pem/key, ${clients[*]/%/.pem/key}"
