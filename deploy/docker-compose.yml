# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# A fresh run key first, readable by the image's user (uid 10001) alone:
#   mkdir -p deploy/secrets && openssl rand -hex 32 > deploy/secrets/run.key
#   chmod 600 deploy/secrets/run.key && sudo chown 10001 deploy/secrets/run.key
# docker compose -f deploy/docker-compose.yml up --build
name: dnmpc-triangle
services:
  supervisor:
    image: dnmpc:0.1.0
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command: [dnmpc, supervisor, /etc/dnmpc/scenario.toml, --listen, 'tcp/0.0.0.0:7447', --run, triangle, --out, /runs/triangle, --clock, lockstep, --key-file, /run/secrets/run_key]
    volumes:
      - ../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro
      - ../runs:/runs
    secrets:
      - run_key
    restart: 'no'
  agent-1:
    image: dnmpc:0.1.0
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, --id, '1', --connect, 'tcp/supervisor:7447', --run, triangle, --key-file, /run/secrets/run_key]
    volumes:
      - ../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro
    secrets:
      - run_key
    depends_on:
      - supervisor
    restart: on-failure
  agent-2:
    image: dnmpc:0.1.0
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, --id, '2', --connect, 'tcp/supervisor:7447', --run, triangle, --key-file, /run/secrets/run_key]
    volumes:
      - ../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro
    secrets:
      - run_key
    depends_on:
      - supervisor
    restart: on-failure
  agent-3:
    image: dnmpc:0.1.0
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, --id, '3', --connect, 'tcp/supervisor:7447', --run, triangle, --key-file, /run/secrets/run_key]
    volumes:
      - ../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro
    secrets:
      - run_key
    depends_on:
      - supervisor
    restart: on-failure
secrets:
  run_key:
    file: ./secrets/run.key
