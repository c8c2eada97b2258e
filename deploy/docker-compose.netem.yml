# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# Kernel-level delay and loss by tc/netem inside each agent's container (NETEM: netem arguments):
# docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.netem.yml up
services:
  agent-1:
    cap_add:
      - NET_ADMIN
    user: root
    entrypoint: [/dnmpc/deploy/netem-entrypoint.sh]
    environment:
      NETEM: delay 100ms 50ms distribution normal loss 1%
  agent-2:
    cap_add:
      - NET_ADMIN
    user: root
    entrypoint: [/dnmpc/deploy/netem-entrypoint.sh]
    environment:
      NETEM: delay 100ms 50ms distribution normal loss 1%
  agent-3:
    cap_add:
      - NET_ADMIN
    user: root
    entrypoint: [/dnmpc/deploy/netem-entrypoint.sh]
    environment:
      NETEM: delay 100ms 50ms distribution normal loss 1%
