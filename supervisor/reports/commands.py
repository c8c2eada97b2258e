"""`dnmpc design` and `dnmpc report`: the offline design with its figures, and a run's report
regenerated from its directory (registered on the app in supervisor/cli.py)."""

from __future__ import annotations

import sys

import typer

from benchmarks.cli import emit
from supervisor.launch.commands import ExitError


def design_cmd(
    scenario: str = typer.Argument(..., help="Scenario TOML file."),
    agent: int = typer.Option(-1, "--agent", help="Agent id (fleet: default all; single system: 0)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    out: str = typer.Option("", "--out", help="Figure folder (default runs/<scenario>/design)."),
    online_run: bool = typer.Option(True, "--online/--no-online", help="Also run Algorithm 1 online."),
) -> None:
    """Offline robust design (Alg. 2-6) and the Algorithm 1 online run, with figures."""
    from pathlib import Path

    from supervisor.scenario.files import load_any
    from supervisor.scenario.schema import FleetScenario

    sc = load_any(scenario)
    if isinstance(sc, FleetScenario):
        return design_fleet(sc, agent, as_json, out)
    # a single system's design only: the LMIs' cvxpy is 1.3 s of CPU to import, which a fleet never uses
    from agents.design.pipeline import design, online
    from supervisor.reports.design_figures import write_figures
    from supervisor.reports.design_text import design_text
    from supervisor.scenario.resolve import design_inputs

    if agent not in (-1, 0):
        raise ExitError(f"--agent: {sc.name} is a single-system scenario; only agent 0 exists")
    inp = design_inputs(sc)
    d = design(inp)
    report = dict(d.report)
    res = None
    if online_run:
        report["online"], res = online(inp, d)
    folder = Path(out) if out else Path("runs") / sc.name / "design"
    report["figures"] = [str(p) for p in write_figures(d, inp, res, folder)]
    report["scenario"] = sc.name
    emit(report, as_json, design_text(report, folder))


def design_fleet(sc, agent: int, as_json: bool, out: str) -> None:
    """Algorithm 8 per agent of a fleet scenario, and the graph checks of Theorem 5.5.3."""
    from pathlib import Path

    from agents.design.fleet import design_agent
    from agents.design.small_gain import has_spanning_tree, strongly_connected
    from supervisor.reports.design_figures import write_fleet_figure
    from supervisor.reports.design_text import fleet_design_text
    from supervisor.scenario.resolve import fleet_design_inputs

    ids = [a.id for a in sc.agents] if agent == -1 else [agent]
    reports = [design_agent(fleet_design_inputs(sc, i)) for i in ids]
    order, A = sc.adjacency()
    leader = sc.leader
    graph = {"strongly_connected": strongly_connected(A),
             "spanning_tree_from_leader": None if leader is None else has_spanning_tree(A, order.index(leader)),
             "receives_from": {str(k): v for k, v in sc.receives_from().items()}}
    folder = Path(out) if out else Path("runs") / sc.name / "design"
    result = {"scenario": sc.name, "delta_bar_s": sc.delta_bar, "graph": graph, "agents": reports,
              "figures": [str(write_fleet_figure(reports, folder))]}
    emit(result, as_json, fleet_design_text(result))


def report_cmd(run_dir: str = typer.Argument(..., help="A run directory written by `dnmpc up`.")) -> None:
    """Regenerate a run's event table, summary (what derives from its event log and scenario), figures and HTML page."""
    from pathlib import Path

    from supervisor.reports.event_table import write_event_table
    from supervisor.reports.report import write_report
    from supervisor.reports.summary import regenerate

    if not (Path(run_dir) / "events.jsonl").exists():
        raise ExitError(f"{run_dir}: not a run directory (no events.jsonl)")
    print(write_event_table(Path(run_dir)), file=sys.stderr)  # a crashed run's too: from its complete lines
    if regenerate(Path(run_dir)) is not None:
        print(Path(run_dir) / "summary.json", file=sys.stderr)
    for f in write_report(Path(run_dir)):
        print(f, file=sys.stderr)
