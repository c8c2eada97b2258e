# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# docker compose -f deploy/docker-compose.yml up --build
name: dnmpc-triangle
services:
  supervisor:
    image: "dnmpc:0.1.0"
    build:
      context: ".."
      dockerfile: deploy/Dockerfile
    command: [dnmpc, supervisor, /etc/dnmpc/scenario.toml, "--listen", "tcp/0.0.0.0:7447", "--run", triangle, "--out", /runs/triangle, "--clock", lockstep]
    volumes:
      - "../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro"
      - "../runs:/runs"
    restart: "no"
  agent-1:
    image: "dnmpc:0.1.0"
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, "--id", "1", "--connect", "tcp/supervisor:7447", "--run", triangle]
    volumes:
      - "../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro"
    depends_on:
      - supervisor
    restart: on-failure
  agent-2:
    image: "dnmpc:0.1.0"
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, "--id", "2", "--connect", "tcp/supervisor:7447", "--run", triangle]
    volumes:
      - "../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro"
    depends_on:
      - supervisor
    restart: on-failure
  agent-3:
    image: "dnmpc:0.1.0"
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, "--id", "3", "--connect", "tcp/supervisor:7447", "--run", triangle]
    volumes:
      - "../scenarios/triangle.toml:/etc/dnmpc/scenario.toml:ro"
    depends_on:
      - supervisor
    restart: on-failure
