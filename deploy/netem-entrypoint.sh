#!/bin/sh
# Entry point of docker-compose.netem.yml: shape this container's traffic with tc/netem
# (NETEM holds netem's arguments, e.g. "delay 100ms 50ms loss 1%"), then run the command
# as the unprivileged dnmpc user. Needs the NET_ADMIN capability and root to start.
set -eu
if [ -n "${NETEM:-}" ]; then
    # shellcheck disable=SC2086  # NETEM is a list of netem arguments
    tc qdisc replace dev "${NETEM_DEV:-eth0}" root netem $NETEM
    echo "netem on ${NETEM_DEV:-eth0}: $NETEM" >&2
fi
exec setpriv --reuid=dnmpc --regid=dnmpc --init-groups "$@"
