"""`dnmpc bench ...`: the benchmarks' commands, each printing a table, or with --json one JSON object
(and nothing else) on stdout. The bench modules are imported by their command: `dnmpc` starts lean."""

from __future__ import annotations

import json
import sys

import typer

bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks; results as JSON with --json.")


def emit(result: dict, as_json: bool, text: str) -> None:
    if as_json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        print(text)


def fleet_sizes(agents: str, least: int) -> tuple[int, ...]:
    """--agents: comma-separated fleet sizes, each at least ``least``."""
    try:
        sizes = tuple(int(v) for v in agents.split(","))
    except ValueError:
        raise ValueError(f"--agents: expected comma-separated integers, got {agents!r}") from None
    if any(n < least for n in sizes):
        raise ValueError(f"--agents: every N must be >= {least}, got {agents}")
    return sizes


@bench_app.command("codecs")
def bench_codecs(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    plans: int = typer.Option(100, min=1, help="Plans per horizon."),
) -> None:
    """Size, accuracy and speed of every trajectory codec (n = 6, np = 20 and 40)."""
    from benchmarks import codecs

    result = codecs.run(count=plans)
    emit(result, as_json, codecs.table(result))


@bench_app.command("bus")
def bench_bus(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    round_trips: int = typer.Option(2000, min=10, help="Timed round trips after the warm-up."),
) -> None:
    """Round trip of packets between two OS processes over Zenoh on loopback."""
    from benchmarks import bus

    result = bus.run(round_trips)
    emit(result, as_json, bus.table(result))


@bench_app.command("solver")
def bench_solver(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    steps: int = typer.Option(200, min=10, help="Closed-loop steps per horizon."),
) -> None:
    """OCP solve time of an AUV agent with two neighbours on crossing courses, against IPOPT."""
    from benchmarks import solver

    result = solver.run(steps=steps)
    emit(result, as_json, solver.table(result))


@bench_app.command("transitions")
def bench_transitions(
    agents: str = typer.Option("4,8,16", "--agents", help="Fleet sizes N, comma separated."),
    trials: int = typer.Option(20, "--trials", min=1, help="Trials K per N (antipodal and random alternately)."),
    jobs: int = typer.Option(1, "--jobs", min=1, help="Trials run at once, each its own OS process."),
    keep_right: float = typer.Option(1.0, "--keep-right", min=0.0, help="Right-of-way offset unit, R_min; 0: off."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Labelled point-to-point transitions: success rate (95 % Wilson interval) per N, separation, fallbacks."""
    from benchmarks import transitions

    result = transitions.run(fleet_sizes(agents, 2), trials, jobs, keep_right)
    emit(result, as_json, transitions.table(result))


@bench_app.command("fleet")
def bench_fleet(
    agents: str = typer.Option("3,5,10,20,50", "--agents", help="Fleet sizes N (>= 3), comma separated."),
    duration: float = typer.Option(20.0, "--duration", min=1.0, max=3600.0, help="Simulated seconds per run."),
    codec: str = typer.Option(None, "--codec", help="Codec of every agent (default: the V's)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Lockstep `dnmpc up` runs of echelons of N AUVs: real-time factor, CPU by phase, against a lower bound."""
    from benchmarks import fleet

    result = fleet.run(fleet_sizes(agents, 3), duration, codec)
    emit(result, as_json, fleet.table(result))


@bench_app.command("agent")
def bench_agent(as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """Agent process start-to-first-solve time and peak memory, per codec."""
    from benchmarks import agent

    result = agent.run()
    emit(result, as_json, agent.table(result))


@bench_app.command("cluster")
def bench_cluster(as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """The triangle in `dnmpc cluster up` against `dnmpc up`: summary, start-up, a 2 s link cut (root)."""
    from benchmarks import cluster
    from supervisor.launch.netns import require_root

    require_root("dnmpc bench cluster")
    result = cluster.run()
    emit(result, as_json, cluster.describe(result))


@bench_app.command("view")
def bench_view(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    pairs: int = typer.Option(5, min=1, help="Pairs of runs without and with the view, alternated."),
) -> None:
    """What the live view costs a lockstep run: loop time with the view and a page attached, as a ratio."""
    from benchmarks import view

    result = view.run(pairs)
    emit(result, as_json, view.table(result))
