"""Figures of a fleet run (SVG) and the page tying them together, index.html (thesis Figs 5.6-5.16).

Everything is read back from the run directory (events.jsonl, summary.json,
the scenario copy), so `dnmpc report RUN_DIR` regenerates it after the fact,
or after a crash.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from supervisor.reports.design_figures import save  # noqa: E402
from supervisor.reports.page import run_page  # noqa: E402
from supervisor.runtime.recorder import read_events  # noqa: E402
from supervisor.scenario.files import load_any  # noqa: E402
from supervisor.scenario.schema import FleetScenario  # noqa: E402

MARK_EVERY = 10  # heading markers every 10 recorded samples, as in Fig. 5.6


def _states(events):
    t, xs = [], defaultdict(list)
    for e in events:
        if e["ev"] == "state":
            t.append(e["t"])
            for k, v in e["x"].items():
                xs[int(k)].append(v)
    return np.array(t), {k: np.array(v) for k, v in sorted(xs.items())}


def _trajectory(run_dir: Path, t, xs: dict) -> Path:
    """Positions with heading arrows."""
    fig, ax = plt.subplots(figsize=(8, 6))
    for i, x in xs.items():
        (line,) = ax.plot(x[:, 0], x[:, 1], lw=1.2, label=f"agent {i}")
        ax.plot(*x[0, :2], "o", color=line.get_color())
        k = slice(0, None, MARK_EVERY)
        ax.quiver(x[k, 0], x[k, 1], np.cos(x[k, 2]), np.sin(x[k, 2]), color=line.get_color(), width=0.003,
                  scale=40, alpha=0.7)
    ax.set_aspect("equal")
    ax.set_title("Fleet trajectory (circles: initial positions; arrows: heading)")
    ax.legend()
    return save(fig, run_dir / "trajectory.svg")


def _states_figure(run_dir: Path, t, xs: dict) -> Path:
    """Heading, turn rate and speed over time."""
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, x in xs.items():
        axs[0].plot(t, np.rad2deg(x[:, 2]), label=f"agent {i}")
        if x.shape[1] >= 6:  # rates are states of the AUV only (a unicycle's are its inputs)
            axs[1].plot(t, np.rad2deg(x[:, 5]))
            axs[2].plot(t, np.hypot(x[:, 3], x[:, 4]))
    axs[0].set_ylabel("heading (deg)")
    axs[1].set_ylabel("turn rate (deg/s)")
    axs[2].set_ylabel("speed")
    axs[2].set_xlabel("t (s)")
    axs[0].legend(fontsize=7)
    return save(fig, run_dir / "states.svg")


def _over_time(fig, ax, ylabel: str, title: str, path: Path, **legend) -> Path:
    """A figure over simulated time, labelled, with its legend, saved."""
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(**legend)
    return save(fig, path)


def _distances(run_dir: Path, t, xs: dict, summary: dict) -> Path:
    """Every pair's distance against R_min."""
    fig, ax = plt.subplots(figsize=(8, 4))
    ids = list(xs)
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            ax.plot(t, np.linalg.norm(xs[ids[a]][:, :2] - xs[ids[b]][:, :2], axis=1), label=f"{ids[a]}-{ids[b]}")
    if "r_min" in summary:
        ax.axhline(summary["r_min"], color="r", ls="--", label="$R_{min}$")
    return _over_time(fig, ax, "distance", "Inter-agent distances", run_dir / "distances.svg", fontsize=7, ncol=3)


def _delays(run_dir: Path, events: list[dict]) -> Path | None:
    """Per-link delays over time."""
    links = defaultdict(list)
    for e in events:
        if e["ev"] == "packet":
            links[(e["src"], e["dst"])].append((e["t"], e["delay"], e["fate"] == "delivered"))
    if not links:
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    for (src, dst), v in sorted(links.items()):
        v = np.array(v)
        ax.plot(v[:, 0], v[:, 1], ".", ms=2, label=f"{src}->{dst}")
    return _over_time(fig, ax, "delay (s)", "Per-link delays (above the threshold: lost)", run_dir / "delays.svg",
                      fontsize=6, ncol=4)


def _controls_costs(run_dir: Path, events: list[dict]) -> Path | None:
    """Total thrust and normalised cost per agent."""
    controls, costs = defaultdict(list), defaultdict(list)
    for e in events:
        if e["ev"] == "control":
            controls[e["id"]].append([e["t"], *e["u"]])
            if e["cost"] is not None:
                costs[e["id"]].append((e["t"], e["cost"]))
    if not controls:
        return None
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, v in sorted(controls.items()):
        v = np.array(v)
        ax1.step(v[:, 0], v[:, 1:].sum(axis=1), where="post", lw=0.8, label=f"agent {i}")
    for _, v in sorted(costs.items()):
        v = np.array(v)
        ax2.semilogy(v[:, 0], v[:, 1] / max(v[:, 1].max(), 1e-12), lw=0.8)
    ax1.set_ylabel("total thrust")
    ax1.legend(fontsize=7)
    ax2.set_ylabel("normalised cost V/max V")
    ax2.set_xlabel("t (s)")
    return save(fig, run_dir / "controls_costs.svg")


def _small_gain(run_dir: Path, summary: dict) -> Path | None:
    """Every agent's small-gain margin over time."""
    margins_path = run_dir / "small_gain.json"
    if not margins_path.exists():
        return None
    # V^i - max_j gamma_ij(V^j) [5.62] over time, as Fig. 5.16 for the leader
    margins = json.loads(margins_path.read_text())
    leader = summary.get("small_gain", {}).get("leader")
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for i, m in sorted(margins.items(), key=lambda kv: int(kv[0])):
        if m["t"]:
            bold = leader is not None and int(i) == leader
            ax.plot(m["t"], m["margin"], lw=1.4 if bold else 0.7,
                    label=f"agent {i}" + (" (leader)" if bold else ""))
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=1e-3)
    return _over_time(fig, ax, "small-gain margin", "V^i - max_j gamma_ij(V^j) [5.62]: the condition holds above 0",
                      run_dir / "small_gain.svg", fontsize=7)


def write_report(run_dir: Path) -> list[Path]:
    run_dir = Path(run_dir)
    events = read_events(run_dir / "events.jsonl")
    # a run whose supervisor died has no summary: the page says so
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {
        "complete": False}
    t, xs = _states(events)
    if not len(t):
        raise ValueError(f"{run_dir}: the event log holds no recorded state")
    figures = [_trajectory(run_dir, t, xs), _states_figure(run_dir, t, xs), _distances(run_dir, t, xs, summary),
               _delays(run_dir, events), _controls_costs(run_dir, events), _small_gain(run_dir, summary)]
    files = [f for f in figures if f is not None]
    sc = _scenario(run_dir)
    summary.setdefault("scenario", sc.name if sc else run_dir.name)
    (run_dir / "index.html").write_text(run_page(summary, events, sc.formation_target if sc else None, files))
    return [*files, run_dir / "index.html"]


def _scenario(run_dir: Path) -> FleetScenario | None:
    """The run's scenario copy, or None when it kept no fleet scenario."""
    scen = next((run_dir / f for f in ("scenario.toml", "scenario.json") if (run_dir / f).exists()), None)
    sc = load_any(scen) if scen is not None else None
    return sc if isinstance(sc, FleetScenario) else None
