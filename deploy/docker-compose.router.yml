# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# Through a zenohd router with mutual TLS and access control (certificates: deploy/make-certs.sh deploy/certs router supervisor agent-1 agent-2 agent-3 view):
# docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.router.yml up
services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: [-c, /etc/zenoh/router-tls-acl.json5]
    volumes:
      - ./zenoh:/etc/zenoh:ro
      - ./certs:/etc/zenoh/certs:ro
    ports:
      - 7447:7447
    restart: unless-stopped
  supervisor:
    command: [dnmpc, supervisor, /etc/dnmpc/scenario.toml, --connect, 'tls/zenohd:7447', --run, triangle, --out, /runs/triangle, --clock, lockstep, --key-file, /run/secrets/run_key, --tls-dir, /etc/dnmpc/certs]
    volumes:
      - ./certs:/etc/dnmpc/certs:ro
    depends_on:
      - zenohd
  agent-1:
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, --id, '1', --connect, 'tls/zenohd:7447', --run, triangle, --key-file, /run/secrets/run_key, --tls-dir, /etc/dnmpc/certs]
    volumes:
      - ./certs:/etc/dnmpc/certs:ro
    depends_on:
      - zenohd
      - supervisor
  agent-2:
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, --id, '2', --connect, 'tls/zenohd:7447', --run, triangle, --key-file, /run/secrets/run_key, --tls-dir, /etc/dnmpc/certs]
    volumes:
      - ./certs:/etc/dnmpc/certs:ro
    depends_on:
      - zenohd
      - supervisor
  agent-3:
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, --id, '3', --connect, 'tls/zenohd:7447', --run, triangle, --key-file, /run/secrets/run_key, --tls-dir, /etc/dnmpc/certs]
    volumes:
      - ./certs:/etc/dnmpc/certs:ro
    depends_on:
      - zenohd
      - supervisor
