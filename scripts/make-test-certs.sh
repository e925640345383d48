#!/usr/bin/env bash
# Makes a throw-away PKI for trying out and testing TLS with mutual authentication:
#   ca.pem, ca.key                  the test CA (give ca.pem to every process)
#   coordinator.pem, coordinator.key   server certificate, SAN DNS:localhost, IP:127.0.0.1
#                                   (and any names given with --san)
#   router.pem, router.key          the same for a router (CN "dlga router"; the coordinator's
#                                   certificate is then its client certificate)
#   evaluator.pem, evaluator.key    client certificate signed by the test CA (CN "dlga evaluator")
#   observer.pem, observer.key      another one (CN "dlga observer": the ACL example lets it
#                                   read the status only)
#   rogue-ca.pem, rogue-ca.key      a second, untrusted CA
#   rogue.pem, rogue.key            a client certificate signed by the rogue CA (must be refused)
#   expiring.pem, expiring.key      with --expiring S only: an evaluator's certificate of the test
#                                   CA that expires S seconds from now (for the expiry test)
#
#   scripts/make-test-certs.sh DIR [--days N] [--san DNS:coordinator.example,IP:10.0.0.5] [--expiring S]
#
# Keys are unencrypted EC P-256 and certificates short-lived (2 days by default): for tests and
# trials only. For a deployment, use your own CA and keep its key off the machines.
set -euo pipefail

usage() {
  sed -n '2,18p' "$0" >&2
  exit 2
}
[[ $# -ge 1 ]] || usage
dir=$1
shift
days=2
extra_san=
expiring=
while [[ $# -gt 0 ]]; do
  case $1 in
    --days) days=${2:?--days needs a number}; shift 2 ;;
    --san) extra_san=,${2:?--san needs a list like DNS:host,IP:10.0.0.5}; shift 2 ;;
    --expiring) expiring=${2:?--expiring needs a number of seconds}; shift 2 ;;
    *) usage ;;
  esac
done
if ! command -v openssl >/dev/null; then
  echo "error: openssl not found; install it (e.g. apt-get install openssl)" >&2
  exit 1
fi
mkdir -p "$dir"
cd "$dir"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# A self-signed CA: NAME SUBJECT
ca() {
  key "$1.key"
  openssl req -x509 -new -key "$1.key" -out "$1.pem" -days "$days" -subj "/CN=$2" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
}

# A leaf signed by a CA: NAME CA SUBJECT EXTENDED-KEY-USAGE SAN
leaf() {
  key "$1.key"
  openssl req -new -key "$1.key" -out "$tmp/$1.csr" -subj "/CN=$3" 2>/dev/null
  cat >"$tmp/$1.ext" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=$4
subjectAltName=$5
EOF
  openssl x509 -req -in "$tmp/$1.csr" -CA "$2.pem" -CAkey "$2.key" -CAcreateserial \
    -CAserial "$tmp/$2.srl" -out "$1.pem" -days "$days" -extfile "$tmp/$1.ext" 2>/dev/null
}

# A leaf of the test CA valid from a minute ago to SECONDS from now (openssl x509 counts in days,
# openssl ca takes exact dates): NAME SUBJECT SECONDS
expiring_leaf() {
  key "$1.key"
  openssl req -new -key "$1.key" -out "$tmp/$1.csr" -subj "/CN=$2" 2>/dev/null
  mkdir -p "$tmp/db"
  : >"$tmp/db/index.txt"
  echo 01 >"$tmp/db/serial"
  cat >"$tmp/ca.cnf" <<EOF
[ca]
default_ca = test
[test]
database = $tmp/db/index.txt
new_certs_dir = $tmp/db
serial = $tmp/db/serial
default_md = sha256
policy = any
[any]
commonName = supplied
[leaf]
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=clientAuth,serverAuth
subjectAltName=DNS:evaluator
EOF
  openssl ca -batch -config "$tmp/ca.cnf" -cert ca.pem -keyfile ca.key -in "$tmp/$1.csr" \
    -out "$1.pem" -notext -extensions leaf \
    -startdate "$(date -u -d '-1 minute' +%Y%m%d%H%M%SZ)" \
    -enddate "$(date -u -d "+$3 seconds" +%Y%m%d%H%M%SZ)" 2>/dev/null
}

ca ca "dlga test CA"
# Zenoh peers may both accept and open links, so each certificate serves both purposes; the
# names matter only for the side that is connected to (verify_name_on_connect).
leaf coordinator ca "dlga coordinator" serverAuth,clientAuth "DNS:localhost,IP:127.0.0.1$extra_san"
leaf router ca "dlga router" serverAuth,clientAuth "DNS:localhost,IP:127.0.0.1$extra_san"
leaf evaluator ca "dlga evaluator" clientAuth,serverAuth "DNS:evaluator"
leaf observer ca "dlga observer" clientAuth,serverAuth "DNS:observer"
ca rogue-ca "rogue CA"
leaf rogue rogue-ca "rogue evaluator" clientAuth,serverAuth "DNS:evaluator"
if [[ -n $expiring ]]; then
  expiring_leaf expiring "dlga evaluator" "$expiring"
fi
chmod 600 ./*.key

openssl verify -CAfile ca.pem coordinator.pem router.pem evaluator.pem observer.pem >/dev/null
if openssl verify -CAfile ca.pem rogue.pem >/dev/null 2>&1; then
  echo "error: the rogue certificate verifies against the test CA; this should never happen" >&2
  exit 1
fi
echo "made in $(pwd) (valid $days days):"
for f in ca coordinator router evaluator observer rogue-ca rogue; do
  printf '  %-16s %s\n' "$f.pem" "$(openssl x509 -in "$f.pem" -noout -subject -ext subjectAltName 2>/dev/null |
    tr '\n' ' ' | sed 's/  */ /g')"
done
echo "  and the key of each (*.key, unencrypted)"
