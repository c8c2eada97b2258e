"""The `dnmpc` command line: a thin shell over each command's ``main``.

Heavy modules (torch, cvxpy, casadi) are imported inside the commands that
need them, so `dnmpc agent` starts lean. Errors are one line on stderr and a
non-zero exit code; `--json` prints exactly one JSON object on stdout.
"""

from __future__ import annotations

import sys

import typer
import zenoh
from typer._click.exceptions import NoArgsIsHelpError  # typer vendors click; no public alias
from typer.exceptions import TyperException

from benchmarks.cli import bench_app
from supervisor.launch.commands import (
    INSECURE_HELP,
    KEY_FILE_HELP,
    RUN_OPTIONS,
    TLS_HELP,
    ClockMode,
    ExitError,
    cluster_app,
    finite,
    launch_fleet,
    run_key,
    tls_of,
    writable,
)
from supervisor.reports.commands import design_cmd, report_cmd

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, no_args_is_help=True,
                  help="Robust distributed NMPC of vehicle fleets over Zenoh.")
app.add_typer(bench_app, name="bench")
app.add_typer(cluster_app, name="cluster")
app.command("design")(design_cmd)
app.command("report")(report_cmd)


def _fleet(scenario: str):
    from supervisor.scenario.files import load_fleet

    return load_fleet(scenario)


def _logging() -> None:
    import logging

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)


@app.command("supervisor")
def supervisor_cmd(
    scenario: str = typer.Argument(..., help="Fleet scenario TOML file."),
    listen: str = typer.Option("tcp/127.0.0.1:7447", "--listen", help="Zenoh endpoint the agents connect to."),
    connect: str = typer.Option("", "--connect", help="Connect to a Zenoh router here instead of listening."),
    run: str = typer.Option("run", "--run", help="Run name (key expression prefix)."),
    out: str = typer.Option("runs/last", "--out", help="Run directory."),
    seed: int = typer.Option(-1, "--seed", help="Seed of delays and noise (default: the scenario's)."),
    duration: float = typer.Option(None, "--duration", min=0.01, callback=finite,
                                   help="Simulated seconds (default: the scenario's)."),
    clock: ClockMode = typer.Option(ClockMode.lockstep, "--clock", help="lockstep or wall."),
    rtf: float = typer.Option(1.0, "--rtf", min=0.01, callback=finite,
                              help="wall: simulated seconds per wall second."),
    key_file: str = typer.Option("", "--key-file", help=KEY_FILE_HELP),
    insecure: bool = typer.Option(False, "--insecure", help=INSECURE_HELP),
    tls_dir: str = typer.Option("", "--tls-dir", help=TLS_HELP + " name: supervisor."),
    netns_tag: str = typer.Option("", "--netns-tag", help="The network namespaces of `dnmpc cluster up` "
                                  "(the agents' real links to cut)."),
    lease_ms: int = typer.Option(None, "--lease-ms", min=100, help="Zenoh lease (default Zenoh's 10 s)."),
) -> None:
    """The supervisor alone: plants, network emulator, reference clock."""
    import shutil
    from pathlib import Path

    from supervisor.runtime import loop
    from supervisor.scenario.fleet_config import supervisor_config

    _logging()
    sc = _fleet(scenario)
    key = run_key(key_file, insecure, "supervisor")
    seed = sc.seed if seed < 0 else seed
    cfg = supervisor_config(sc, connect or listen, run, Path(out), seed, duration, str(clock), rtf, bool(connect),
                            netns_tag or None, lease_ms)
    writable("--out", out)  # the run keeps what it ran: `dnmpc report` recomputes from it
    shutil.copyfile(scenario, Path(out) / f"scenario{Path(scenario).suffix}")
    code = loop.main(cfg, key=key, tls=tls_of(tls_dir, "supervisor"))
    if code:
        raise typer.Exit(code)


@app.command("agent")
def agent_cmd(
    scenario: str = typer.Argument(..., help="Fleet scenario TOML file."),
    agent_id: int = typer.Option(..., "--id", help="Agent id in the scenario."),
    connect: str = typer.Option("tcp/127.0.0.1:7447", "--connect", help="The supervisor's Zenoh endpoint."),
    run: str = typer.Option("run", "--run", help="Run name (key expression prefix)."),
    key_file: str = typer.Option("", "--key-file", help=KEY_FILE_HELP),
    insecure: bool = typer.Option(False, "--insecure", help=INSECURE_HELP),
    tls_dir: str = typer.Option("", "--tls-dir", help=TLS_HELP + " name: agent-<id>."),
    lease_ms: int = typer.Option(None, "--lease-ms", min=100, help="Zenoh lease (default Zenoh's 10 s)."),
) -> None:
    """One agent alone (Algorithm 7): solve, compress, exchange over Zenoh."""
    import logging
    import os

    from agents import process
    from supervisor.scenario.fleet_config import agent_config

    _logging()
    key = run_key(key_file, insecure, f"agent {agent_id}")
    code = process.main(agent_config(_fleet(scenario), agent_id, connect, run, lease_ms), key=key,
                        tls=tls_of(tls_dir, f"agent-{agent_id}"))
    # Its session is closed and its last event flushed: exit now. The interpreter's teardown of torch
    # (nn codec) took over 10 s with ten agents on a loaded machine, past the launcher's patience.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


@app.command("up")
def up_cmd(
    scenario: str = typer.Argument(..., help="Fleet scenario TOML file."),
    clock: ClockMode = RUN_OPTIONS["clock"],
    rtf: float = RUN_OPTIONS["rtf"],
    seed: int = RUN_OPTIONS["seed"],
    duration: float = RUN_OPTIONS["duration"],
    out: str = RUN_OPTIONS["out"],
    insecure: bool = RUN_OPTIONS["insecure"],
    view: int = typer.Option(None, "--view", min=1, max=65535, help="Serve the live view on 127.0.0.1:PORT "
                             "(its fault buttons sealed with the run's key)."),
    figures: bool = RUN_OPTIONS["figures"],
) -> None:
    """Launch the supervisor and every agent as separate OS processes; write the run directory."""

    def launch(sc, seed, folder):
        from supervisor.launch.launcher import up  # after the gate: a bad scenario is one line, before matplotlib
        from supervisor.scenario.fleet_config import real_links

        real_links(sc, None)  # none without the cluster: refused here, in one line
        return up(scenario, [a.id for a in sc.agents], sc.name, seed, duration, folder, str(clock), rtf,
                  sc.supervisor_timeout, insecure, view=view, figures=figures)

    launch_fleet(scenario, seed, out, launch)


@app.command("view")
def view_cmd(
    connect: str = typer.Option(..., "--connect", help="A Zenoh endpoint of the run (its supervisor or router)."),
    run: str = typer.Option(..., "--run", help="Run name (key expression prefix)."),
    port: int = typer.Option(8050, "--port", min=1, max=65535, help="Serve the page on 127.0.0.1:PORT."),
    scenario: str = typer.Option("", "--scenario", help="The run's scenario: R_min circles, every graph edge "
                                 "and Delta_bar as the loss horizon (without it, edges are learnt)."),
    key_file: str = typer.Option("", "--key-file", help=KEY_FILE_HELP + " The fault buttons' requests are "
                                 "sealed with it; without it the page only watches."),
    insecure: bool = typer.Option(False, "--insecure", help="The run is --insecure: fault requests unsealed."),
    tls_dir: str = typer.Option("", "--tls-dir", help=TLS_HELP + " name: view."),
) -> None:
    """The live page of a running fleet: vehicles, links, agents' status, fault buttons (with the run key)."""
    from supervisor.view.fleet_state import ViewConfig
    from supervisor.view.server import ServerConfig, main

    _logging()
    if key_file and insecure:
        raise ExitError("--key-file and --insecure: give one of them")
    view = ViewConfig.of(run, _fleet(scenario) if scenario else None)
    key = run_key(key_file, False, "view") if key_file else None  # reading needs no key (decisions D3)
    code = main(ServerConfig(view=view, endpoint=connect, port=port, key=key, insecure=insecure,
                             tls=tls_of(tls_dir, "view")))
    if code:
        raise typer.Exit(code)


@app.command("sweep")
def sweep_cmd(
    scenario: str = typer.Argument(None, help="Fleet scenario TOML file (not with --collect)."),
    param: list[str] = typer.Option([], "--param", help="KEY=V1,V2,...: a scenario field and its values "
                                    "(dotted path, e.g. network.delay.high=0.5,1,2); repeat for a grid."),
    seeds: int = typer.Option(3, "--seeds", min=1, help="Seeds per grid point: 1..N."),
    jobs: int = typer.Option(0, "--jobs", min=0, help="Runs at once (default: the number of cores)."),
    duration: float = typer.Option(None, "--duration", min=0.01, callback=finite,
                                   help="Simulated seconds of every run."),
    out: str = typer.Option("", "--out", help="Sweep directory (default runs/sweep-<scenario>)."),
    cell: int = typer.Option(None, "--cell", min=0, help="Run only this grid cell (a Kubernetes Job's index)."),
    emit: str = typer.Option("", "--emit", help="k8s: write a Kubernetes Indexed Job for the grid, run nothing."),
    collect: str = typer.Option("", "--collect", help="A sweep directory: merge its cells into the table."),
    scheduler: str = typer.Option("", "--scheduler", help="A Dask scheduler's address (tcp://HOST:PORT): each "
                                  "cell a task on whichever worker takes it, results gathered here."),
    figures: bool = RUN_OPTIONS["figures"],
) -> None:
    """Network-failure experiments: a grid of lockstep `dnmpc up` runs, a table and figures."""
    import os
    from pathlib import Path

    from supervisor.experiments import sweep as sw

    if collect:
        rows = sw.collect(Path(collect))
        print(f"{collect}: {len(rows)} cells, {sum(r['status'] == 'ok' for r in rows)} ok; "
              f"table.csv, table.parquet, sweep.svg, index.html", file=sys.stderr)
        return
    if scenario is None:
        raise ExitError("sweep: give a SCENARIO (or --collect DIR)")
    if not param:
        raise ExitError("sweep: give at least one --param KEY=V1,V2,...")
    params = [sw.parse_param(p) for p in param]
    sc = _fleet(scenario)
    folder = Path(out) if out else Path("runs") / f"sweep-{sc.name}"
    if emit:
        from supervisor.deploy.k8s import write_sweep_job

        if emit != "k8s":
            raise ExitError(f"--emit {emit}: only k8s is supported")
        print(write_sweep_job(scenario, param, seeds, duration, folder), file=sys.stderr)
        return
    rows = sw.sweep(scenario, params, list(range(1, seeds + 1)), folder, jobs or os.cpu_count() or 1, duration, cell,
                    scheduler or None, figures)
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"sweep {sc.name}: {len(rows)} cells, {len(bad)} not ok; {folder}/table.csv, {folder}/index.html",
          file=sys.stderr)
    if bad:
        raise typer.Exit(1)


@app.command("compose")
def compose_cmd(
    scenario: str = typer.Argument(..., help="Fleet scenario TOML file."),
    out: str = typer.Option("", "--out", help="Write every deploy file (compose, overrides, k8s/) into this "
                            "directory; without it, print docker-compose.yml."),
    clock: ClockMode = typer.Option(ClockMode.lockstep, "--clock", help="The supervisor's clock."),
) -> None:
    """Deploy files of a scenario: docker compose (plain, router, netem) and Kubernetes manifests."""
    from pathlib import Path

    from supervisor.deploy.compose import compose_files, write_deploy

    if not out:
        sys.stdout.write(compose_files(scenario, str(clock))["docker-compose.yml"])
        return
    for f in write_deploy(scenario, Path(out), str(clock)):
        print(f, file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script: one line per error, never a traceback."""
    try:
        # Outside standalone mode click returns typer.Exit's code instead of raising it.
        rv = app(args=argv, prog_name="dnmpc", standalone_mode=False)
        if isinstance(rv, int):
            return rv
    except typer.Exit as exc:
        return exc.exit_code
    except NoArgsIsHelpError as exc:
        print(exc.format_message(), file=sys.stderr)
        return 2
    except TyperException as exc:  # usage errors: bad option, missing argument, ...
        print(f"dnmpc: error: {exc.format_message()}", file=sys.stderr)
        return exc.exit_code
    except (typer.Abort, KeyboardInterrupt):
        print("dnmpc: interrupted", file=sys.stderr)
        return 130
    except (ExitError, ValueError, OSError, RuntimeError, zenoh.ZError) as exc:
        print(f"dnmpc: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
