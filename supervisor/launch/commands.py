"""The options and the shell that `dnmpc up` and `dnmpc cluster up` share, and the `dnmpc cluster`
commands: `up` (supervisor/launch/cluster.py) and `router`, the Zenoh router it runs with --router."""

from __future__ import annotations

import sys
from enum import StrEnum
from pathlib import Path

import typer


class ExitError(Exception):
    """A user-facing failure: printed as one line, exit code 1."""


def finite(param: typer.CallbackParam, value: float | None) -> float | None:
    """A number option must be finite (typer's min lets inf through, and NaN compares false)."""
    import math

    if value is not None and not math.isfinite(value):
        raise ExitError(f"--{param.name}: expected a finite number, got {value}")
    return value


def writable(option: str, folder) -> None:
    """``folder`` exists or is created, and a file can be written in it; checked before any process starts."""
    import tempfile
    from pathlib import Path

    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ExitError(f"{option} {folder}: not a writable directory ({exc.strerror})") from None


KEY_FILE_HELP = "The run key: a file of hex digits (`dnmpc up` writes a fresh one per run; deploy: a secret)."
INSECURE_HELP = "Run without authenticating messages: anyone who reaches the endpoint can steer the fleet."
TLS_HELP = "Mutual TLS to a router: DIR/ca.pem, DIR/<name>.pem, DIR/<name>-key.pem (deploy/make-certs.sh)."


def run_key(key_file: str, insecure: bool, who: str) -> bytes | None:
    """The key every message of the run is authenticated under; None only when --insecure says so."""
    if key_file and insecure:
        raise ExitError("--key-file and --insecure: give one of them")
    if insecure:
        print(f"dnmpc {who}: --insecure: the messages of this run are not authenticated; anyone who reaches "
              "its endpoint can steer its vehicles", file=sys.stderr)
        return None
    if not key_file:
        raise ExitError("--key-file PATH is required: every message of a run is authenticated under its key "
                        "(`dnmpc up` makes one; --insecure runs without)")
    from bus.run_key import read_key_file

    return read_key_file(key_file)


def tls_of(tls_dir: str, name: str):
    from bus.session import Tls

    return Tls.from_dir(tls_dir, name) if tls_dir else None


class ClockMode(StrEnum):
    lockstep = "lockstep"
    wall = "wall"


# The options of a fleet run, `dnmpc up` and `dnmpc cluster up` alike (`dnmpc sweep` takes figures for its cells).
RUN_OPTIONS = {
    "clock": typer.Option(ClockMode.lockstep, "--clock", help="lockstep or wall."),
    "rtf": typer.Option(1.0, "--rtf", min=0.01, callback=finite, help="wall: simulated seconds per wall second."),
    "seed": typer.Option(-1, "--seed", help="Seed (default: the scenario's)."),
    "duration": typer.Option(None, "--duration", min=0.01, callback=finite, help="Simulated seconds."),
    "out": typer.Option("", "--out", help="Run directory (default runs/<scenario>-<seed>)."),
    "insecure": typer.Option(False, "--insecure", help=INSECURE_HELP + " (Default: a fresh key per run.)"),
    "figures": typer.Option(True, "--figures/--no-figures", help="Draw the figures and index.html at the end "
                            "(`dnmpc report RUN_DIR` draws them later)."),
}


def launch_fleet(scenario: str, seed: int, out: str, launch) -> None:
    """A fleet run: the scenario, its seed (-1: the scenario's) and run directory (default
    runs/<scenario>-<seed>), ``launch(sc, seed, folder)`` for the exit code, then the summary on stdout."""
    from supervisor.scenario.files import load_fleet

    sc = load_fleet(scenario)
    seed = sc.seed if seed < 0 else seed
    folder = Path(out) if out else Path("runs") / f"{sc.name}-{seed}"
    writable("--out", folder)  # before any process starts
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
    router: bool = typer.Option(False, "--router", help="Everyone connects to a Zenoh router in its own namespace, "
                                "over mutual TLS under the deploy's access control (needs openssl)."),
    rtf: float = RUN_OPTIONS["rtf"],
    seed: int = RUN_OPTIONS["seed"],
    duration: float = RUN_OPTIONS["duration"],
    out: str = RUN_OPTIONS["out"],
    insecure: bool = RUN_OPTIONS["insecure"],
    figures: bool = RUN_OPTIONS["figures"],
) -> None:
    """`dnmpc up` over real networking: supervisor, agents (and router) in network namespaces on a bridge;
    the scenario's real links ([[network.links]] agent = I: cut, bandwidth_kbit) are cut and capped."""
    from supervisor.launch.cluster import cluster_up
    from supervisor.launch.netns import require_root

    require_root("dnmpc cluster up")
    launch_fleet(scenario, seed, out, lambda sc, seed, folder: cluster_up(scenario, sc, seed, duration, folder,
                                                                          str(clock), rtf, router, insecure, figures))


@cluster_app.command("router")
def router_cmd(
    listen: str = typer.Option(..., "--listen", help="Zenoh endpoint to listen on."),
    lease_ms: int = typer.Option(None, "--lease-ms", min=100, help="Zenoh lease (default Zenoh's 10 s)."),
    config: Path = typer.Option(None, "--config", exists=True, dir_okay=False,
                                help="A zenohd configuration (JSON5) to start from, e.g. its TLS and ACL."),
) -> None:
    """A Zenoh router (router-mode session) until SIGINT/SIGTERM: what `dnmpc cluster up --router` runs."""
    import logging
    import sys

    from bus.session import LEASE_KEY
    from supervisor.launch import router

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    raise typer.Exit(router.main(listen, {LEASE_KEY: lease_ms} if lease_ms else None, config))
