#!/bin/sh
# Certificates for the router's mutual TLS (zenoh/router-tls-acl.json5): a CA, then one certificate
# per participant whose common name is its name: router, supervisor, agent-<id>.
#   deploy/make-certs.sh deploy/certs router supervisor agent-1 agent-2 agent-3
# Keep ca-key.pem off the machines that run the fleet. The router's certificate names the hosts
# clients connect to (zenohd in compose, localhost for a local router); HOSTS replaces that list
# (`dnmpc cluster up --router` gives its router's address: HOSTS=IP:10.77.0.3).
set -eu
dir=$1
shift
mkdir -p "$dir"
cd "$dir"
umask 077
hosts=${HOSTS:-DNS:zenohd,DNS:localhost}
ec="-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes"
[ -f ca.pem ] || openssl req -x509 $ec -keyout ca-key.pem -out ca.pem -days 365 -subj "/CN=dnmpc-ca" 2>/dev/null
for name in "$@"; do
    openssl req $ec -keyout "$name-key.pem" -out "$name.csr" -subj "/CN=$name" \
        -addext "subjectAltName=$hosts" 2>/dev/null
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -out "$name.pem" \
        -days 365 -copy_extensions copy 2>/dev/null
    rm "$name.csr"
done
