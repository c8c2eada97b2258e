"""The options and the shell that `dnmpc up` and `dnmpc cluster up` share, and the `dnmpc cluster`
commands: `up` (supervisor/launch/cluster.py) and `router`, the Zenoh router it runs with --router."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer


class ClockMode(StrEnum):
    lockstep = "lockstep"
    wall = "wall"


# The options of a fleet run, `dnmpc up` and `dnmpc cluster up` alike.
RUN_OPTIONS = {
    "clock": typer.Option(ClockMode.lockstep, "--clock", help="lockstep or wall."),
    "rtf": typer.Option(1.0, "--rtf", min=0.01, help="wall: simulated seconds per wall second."),
    "seed": typer.Option(-1, "--seed", help="Seed (default: the scenario's)."),
    "duration": typer.Option(None, "--duration", min=0.01, help="Simulated seconds."),
    "out": typer.Option("", "--out", help="Run directory (default runs/<scenario>-<seed>)."),
}


def launch_fleet(scenario: str, seed: int, out: str, launch) -> None:
    """A fleet run: the scenario, its seed (-1: the scenario's) and run directory (default
    runs/<scenario>-<seed>), ``launch(sc, seed, folder)`` for the exit code, then the summary on stdout."""
    from supervisor.scenario.files import load_fleet

    sc = load_fleet(scenario)
    seed = sc.seed if seed < 0 else seed
    folder = Path(out) if out else Path("runs") / f"{sc.name}-{seed}"
    code = launch(sc, seed, folder)
    summary = folder / "summary.json"
    if summary.exists():
        print(summary.read_text())
    if code:
        raise typer.Exit(code)


cluster_app = typer.Typer(no_args_is_help=True, help="A local cluster: every process in its own network namespace "
                          "(needs root).")


@cluster_app.command("up")
def cluster_up_cmd(
    scenario: str = typer.Argument(..., help="Fleet scenario TOML file."),
    clock: ClockMode = RUN_OPTIONS["clock"],
    router: bool = typer.Option(False, "--router", help="Everyone connects to a Zenoh router in its own namespace."),
    rtf: float = RUN_OPTIONS["rtf"],
    seed: int = RUN_OPTIONS["seed"],
    duration: float = RUN_OPTIONS["duration"],
    out: str = RUN_OPTIONS["out"],
) -> None:
    """`dnmpc up` over real networking: supervisor, agents (and router) in network namespaces on a bridge;
    the scenario's real links ([[network.links]] agent = I: cut, bandwidth_kbit) are cut and capped."""
    from supervisor.launch.cluster import cluster_up
    from supervisor.launch.netns import require_root

    require_root("dnmpc cluster up")
    launch_fleet(scenario, seed, out, lambda sc, seed, folder: cluster_up(scenario, sc, seed, duration, folder,
                                                                          str(clock), rtf, router))


@cluster_app.command("router")
def router_cmd(
    listen: str = typer.Option(..., "--listen", help="Zenoh endpoint to listen on."),
    lease_ms: int = typer.Option(None, "--lease-ms", min=100, help="Zenoh lease (default Zenoh's 10 s)."),
) -> None:
    """A Zenoh router (router-mode session) until SIGINT/SIGTERM: what `dnmpc cluster up --router` runs."""
    import logging
    import sys

    from bus.session import LEASE_KEY
    from supervisor.launch import router

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    raise typer.Exit(router.main(listen, {LEASE_KEY: lease_ms} if lease_ms else None))
