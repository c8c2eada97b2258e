# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# Through a zenohd router: docker compose -f deploy/docker-compose.yml -f deploy/docker-compose.router.yml up
services:
  zenohd:
    image: "eclipse/zenoh:1.10.2"
    command: ["-c", /etc/zenoh/router.json5]
    volumes:
      - "./zenoh:/etc/zenoh:ro"
    ports:
      - "7447:7447"
    restart: unless-stopped
  supervisor:
    command: [dnmpc, supervisor, /etc/dnmpc/scenario.toml, "--connect", "tcp/zenohd:7447", "--run", triangle, "--out", /runs/triangle, "--clock", lockstep]
    depends_on:
      - zenohd
  agent-1:
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, "--id", "1", "--connect", "tcp/zenohd:7447", "--run", triangle]
    depends_on:
      - zenohd
      - supervisor
  agent-2:
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, "--id", "2", "--connect", "tcp/zenohd:7447", "--run", triangle]
    depends_on:
      - zenohd
      - supervisor
  agent-3:
    command: [dnmpc, agent, /etc/dnmpc/scenario.toml, "--id", "3", "--connect", "tcp/zenohd:7447", "--run", triangle]
    depends_on:
      - zenohd
      - supervisor
