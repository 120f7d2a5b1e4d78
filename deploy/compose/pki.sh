#!/bin/sh
# The fleet's development PKI and policy signing key for the container deployments
# (docs/security.md, deploy/README.md "Transport security and signing"):
#
#   sh pki.sh PKI_DIR [OUT_DIR]
#
# PKI_DIR: made once (kept on later runs, so certificates and key survive restarts): the fleet
# CA (ca.crt, ca.key), server.crt/.key (DNS localhost, rpl-replay, rpl-learner; IP 127.0.0.1),
# learner.crt/.key, operator.crt/.key, actor-<id>.crt/.key for every actor id (`rpl certs`),
# and policy_signing_key.pem / policy_signing_key.pub.pem (`rpl keygen`).
#
# OUT_DIR (the compose file's init service): each container's share, nothing more, as the
# services mount it (read-only) at /var/lib/rpl/tls and /var/lib/rpl/signing:
#   OUT_DIR/servers/   ca.crt, server.*, learner.*, operator.*    rpl-replay and rpl-learner
#   OUT_DIR/signing/   policy_signing_key.pem (0600)              rpl-learner only
#   OUT_DIR/<id>/      ca.crt, actor.crt, actor.key (the pair of actor <id>),
#                      policy_signing_key.pub.pem                 the actor <id> only
# The CA key stays in PKI_DIR, which no service mounts.
#
# Environment: RPL (the rpl binary, default rpl), RPL_FLEET (the fleet name, learner.yaml's
# fleet: default rpl), RPL_ACTOR_IDS (comma-separated, default rpl-actor-0,rpl-actor-1,
# rpl-actor-2: the actors' host names, which actor_id: auto takes), RPL_DNS / RPL_IPS (extra
# comma-separated DNS names / IP addresses of the server certificate, e.g. the address vehicles
# outside the cluster dial), RPL_UID (run as root: the owner given to every file, default
# 10001, the image's user).
set -eu
pki="${1:?usage: pki.sh PKI_DIR [OUT_DIR]}"
out="${2:-}"
rpl="${RPL:-rpl}"
fleet="${RPL_FLEET:-rpl}"
ids="${RPL_ACTOR_IDS:-rpl-actor-0,rpl-actor-1,rpl-actor-2}"
umask 077

if [ ! -f "$pki/ca.key" ]; then
  set -- --out "$pki" --fleet "$fleet" --actor-ids "$ids"
  [ -z "${RPL_DNS:-}" ] || set -- "$@" --dns "$RPL_DNS"
  [ -z "${RPL_IPS:-}" ] || set -- "$@" --ip "$RPL_IPS"
  "$rpl" certs "$@"
else
  echo "pki.sh: keeping the CA and certificates in $pki"
fi
if [ ! -f "$pki/policy_signing_key.pem" ]; then
  "$rpl" keygen --out "$pki"
else
  echo "pki.sh: keeping the policy signing key in $pki"
fi
# An actor id added after the CA was made has no certificate: say so (rpl certs does not add
# to an existing CA).
for id in $(echo "$ids" | tr ',' ' '); do
  if [ ! -f "$pki/actor-$id.crt" ]; then
    echo "pki.sh: no certificate for actor $id in $pki: remove $pki to make a new CA" >&2
    exit 2
  fi
done

[ -n "$out" ] || exit 0
copy() {  # copy DIR FILE...: into DIR (made when missing), mode 0600
  dir="$1"
  shift
  mkdir -p "$dir"
  for f in "$@"; do
    cp "$pki/$f" "$dir/$f.tmp"
    chmod 600 "$dir/$f.tmp"
    mv "$dir/$f.tmp" "$dir/$f"
  done
}
copy "$out/servers" ca.crt server.crt server.key learner.crt learner.key operator.crt operator.key
copy "$out/signing" policy_signing_key.pem
for id in $(echo "$ids" | tr ',' ' '); do
  copy "$out/$id" ca.crt policy_signing_key.pub.pem
  cp "$pki/actor-$id.crt" "$out/$id/actor.crt.tmp"
  cp "$pki/actor-$id.key" "$out/$id/actor.key.tmp"
  chmod 600 "$out/$id/actor.crt.tmp" "$out/$id/actor.key.tmp"
  mv "$out/$id/actor.crt.tmp" "$out/$id/actor.crt"
  mv "$out/$id/actor.key.tmp" "$out/$id/actor.key"
done
if [ "$(id -u)" = 0 ]; then
  chown -R "${RPL_UID:-10001}:${RPL_UID:-10001}" "$pki" "$out"/*
fi
echo "pki.sh: fleet $fleet, actors $ids: files in $out"
