#!/usr/bin/env bash
# Makes a development certificate authority and certificates for Zenoh TLS with mutual authentication.
#
#   deploy/tls/make-dev-certs.sh OUT_DIR [NAME ...]
#
# Writes OUT_DIR/ca.pem (+ ca.key) and, for each NAME (default: router robot operator viewer),
# NAME.pem and NAME.key signed by that CA, with NAME as the certificate's common name (which Zenoh's
# access control matches as cert_common_names) and localhost / 127.0.0.1 as subject alternative names.
# For development and tests only: a real deployment uses the lab's own CA and keeps keys off the repo.
set -euo pipefail
out=${1:?usage: make-dev-certs.sh OUT_DIR [NAME ...]}
shift || true
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(router robot operator viewer)
days=${TETRA_CERT_DAYS:-365}
mkdir -p "$out"
umask 077
if [ ! -f "$out/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days "$days" \
    -subj "/CN=tetra-teleop development CA" -keyout "$out/ca.key" -out "$out/ca.pem" 2>/dev/null
fi
for name in "${names[@]}"; do
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -subj "/CN=$name" \
    -keyout "$out/$name.key" -out "$out/$name.csr" 2>/dev/null
  printf 'subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n' > "$out/$name.ext"
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
    -days "$days" -extfile "$out/$name.ext" -out "$out/$name.pem" 2>/dev/null
  rm -f "$out/$name.csr" "$out/$name.ext"
done
chmod 644 "$out"/*.pem
echo "certificates in $out: ca.pem ${names[*]/%/.pem}"
