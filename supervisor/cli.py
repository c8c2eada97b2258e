"""The `dnmpc` command line: a thin shell over each command's ``main``.

Heavy modules (torch, cvxpy, casadi) are imported inside the commands that
need them, so `dnmpc agent` starts lean. Errors are one line on stderr and a
non-zero exit code; `--json` prints exactly one JSON object on stdout.
"""

from __future__ import annotations

import json
import sys

import typer
from typer._click.exceptions import NoArgsIsHelpError  # typer vendors click; no public alias
from typer.exceptions import TyperException

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, no_args_is_help=True,
                  help="Robust distributed NMPC of vehicle fleets over Zenoh.")
bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks; results as JSON with --json.")
app.add_typer(bench_app, name="bench")


class ExitError(Exception):
    """A user-facing failure: printed as one line, exit code 1."""


def emit(result: dict, as_json: bool, text: str) -> None:
    if as_json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        print(text)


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
    rtt = result["rtt_us"]
    emit(result, as_json, f"rtt p50 {rtt['p50']:.0f} us, p99 {rtt['p99']:.0f} us, "
                          f"{result['msgs_per_s']:.0f} msgs/s, {result['packet_bytes']} B per packet")


@bench_app.command("solver")
def bench_solver(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    steps: int = typer.Option(200, min=10, help="Closed-loop steps per horizon."),
) -> None:
    """OCP solve time of an AUV agent with two neighbours on crossing courses, against IPOPT."""
    from benchmarks import solver

    result = solver.run(steps=steps)
    lines = [f"Np={r['np']:>2} Nc={r['nc']}: solve p50 {r['solve_ms']['p50']:.2f} ms, "
             f"p95 {r['solve_ms']['p95']:.2f} ms, "
             f"max {r['solve_ms']['max']:.1f} ms, failures {r['failures']}/{r['solves']}; IPOPT p50 "
             f"{r['baseline_solve_ms']['p50']:.2f} ms ({r['speedup_p50']:.1f}x); min separation "
             f"{r['min_separation']:.2f} (R_min {r['r_min']})" for r in result["runs"]]
    emit(result, as_json, "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script: one line per error, never a traceback."""
    try:
        app(args=argv, prog_name="dnmpc", standalone_mode=False)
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
    except (ExitError, ValueError, OSError, RuntimeError) as exc:
        print(f"dnmpc: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
