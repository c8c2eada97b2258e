"""The HTML pages of a run and of a sweep: one self-contained file each (styles and SVG figures
inline, no script, nothing fetched), readable offline and publishable as it is."""

from __future__ import annotations

import html
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from bus.messages import SUPERVISOR_LOST

STYLE = """
body{font:15px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{margin-bottom:.2em}h2{margin-top:1.6em;border-bottom:1px solid #ddd}
.sub{color:#666}table{border-collapse:collapse;margin:.6em 0}td,th{padding:.25em .7em;text-align:right}
th{text-align:left;font-weight:600}tr:nth-child(even){background:#f6f6f6}thead th{border-bottom:2px solid #ccc}
.verdicts{display:flex;gap:1em;flex-wrap:wrap}.verdict{border-radius:6px;padding:.6em 1em;min-width:14em}
.pass{background:#e3f4e3;border:1px solid #7bc67b}.fail{background:#fbe3e3;border:1px solid #e07b7b}
.none{background:#eee;border:1px solid #bbb}.verdict b{display:block;font-size:1.15em}
figure{margin:1em 0}figure svg{max-width:100%;height:auto}figcaption{color:#555}
"""


def fmt(v, unit: str = "", digits: int = 3) -> str:
    """A number for a reader: ``digits`` significant digits and its unit; None and NaN as a dash."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;" if v is None or math.isnan(v) else ("&infin;" if v > 0 else "&minus;&infin;")
    if isinstance(v, bool):
        return "yes" if v else "no"
    text = f"{v:d}" if isinstance(v, int) else f"{v:.{digits}g}"
    return f"{text}&nbsp;{unit}" if unit else text


def table(head: list[str], rows: list[list[str]]) -> str:
    """An HTML table of cells already escaped or formatted."""
    th = "".join(f"<th>{h}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def verdict(title: str, passed: bool | None, detail: str) -> str:
    cls, word = {True: ("pass", "PASS"), False: ("fail", "FAIL"), None: ("none", "n/a")}[passed]
    return f'<div class="verdict {cls}" data-verdict="{cls}">{html.escape(title)}<b>{word}</b>{detail}</div>'


def verdicts(s: dict, formation_target: float | None) -> str:
    sep, r_min = s.get("min_separation"), s.get("r_min")
    rms = (s.get("formation_error") or {}).get("rms_after_settle")
    sg = s.get("small_gain") or {}
    return '<div class="verdicts">' + "".join([
        verdict("Separation", None if sep is None or r_min is None else sep >= r_min and not s.get("collisions"),
                f"min {fmt(sep, 'm')} against R<sub>min</sub> {fmt(r_min, 'm')}; "
                f"{fmt(s.get('collisions'))} samples below"),
        verdict("Formation", None if rms is None or formation_target is None else rms <= formation_target,
                f"RMS after settling {fmt(rms, 'm')} against the target {fmt(formation_target, 'm')}"),
        verdict("Constraints", None if "constraint_violations" not in s else s["constraint_violations"] == 0,
                f"{fmt(s.get('constraint_violations'))} samples outside the state bounds"),
        verdict("Small gain [5.62]", sg.get("leader_holds"),
                f"leader's smallest margin {fmt(sg.get('leader_min_margin'))}"),
    ]) + "</div>"


def _pct(part, whole) -> str:
    return fmt(100.0 * part / whole, "%") if part is not None and whole else "&ndash;"


def summary_table(s: dict) -> str:
    p, d, sm = s.get("packets") or {}, s.get("delay_s") or {}, s.get("solve_ms") or {}
    c = s.get("compression") or {}
    sent = sum(p.get(k, 0) for k in ("delivered", "lost_threshold", "lost_random", "lost_link"))
    rtf = s["sim_time_s"] / s["wall_time_s"] if s.get("wall_time_s") and s.get("sim_time_s") else None
    rows = [
        ["simulated time", fmt(s.get("sim_time_s"), "s")], ["wall time", fmt(s.get("wall_time_s"), "s")],
        ["real-time factor", fmt(rtf)], ["agents", fmt(s.get("n_agents"))],
        ["plans sent", fmt(p.get("sent"))], ["deliveries (plan x link)", fmt(p.get("delivered"))],
        *[[f"lost: {k.removeprefix('lost_')}", f"{fmt(p.get(k))} ({_pct(p.get(k), sent)})"]
          for k in ("lost_threshold", "lost_random", "lost_link", "lost_down") if k in p],
        ["rejected (malformed or unauthenticated)", fmt(p.get("rejected"))],
        ["delay p50 / p95 / max", " / ".join(fmt(d.get(k), "s") for k in ("p50", "p95", "max"))],
        ["solve time p50 / p95 / max", " / ".join(fmt(sm.get(k), "ms") for k in ("p50", "p95", "max"))],
        ["solves / solver failures", f"{fmt(s.get('solves'))} / {fmt(s.get('solver_failures'))}"],
        ["deadline misses", fmt(s.get("deadline_misses"))],
        ["codec / compression [5.19]", f"{html.escape(str(c.get('codec')))} / {_pct(c.get('ratio'), 1.0)}"],
        ["codec max position error", fmt(c.get("max_error"), "m")],
        ["clock offset error max", fmt(None if (s.get("clock_sync") or {}).get("offset_error_max") is None
                                       else 1e3 * s["clock_sync"]["offset_error_max"], "ms")],
        ["formation error, final", fmt((s.get("formation_error") or {}).get("final"), "m")],
        ["complete", fmt(s.get("complete", True))],
    ]
    return table(["quantity", "value"], rows)


def agent_table(events: list[dict], summary: dict) -> str:
    """Per agent: solves, fallbacks by kind, solve times, slacks and codec errors where the log has
    them, the packets it received, its processes' peak memory where the launcher measured it."""
    solves, fallbacks, ms, slack, codec = (defaultdict(int), defaultdict(lambda: defaultdict(int)),
                                           defaultdict(list), defaultdict(list), defaultdict(list))
    recv = defaultdict(lambda: defaultdict(int))
    for e in events:
        if e["ev"] == "control" and e["source"] != SUPERVISOR_LOST:
            i = e["id"]
            solves[i] += 1
            ms[i].append(e["solve_ms"])
            if e["source"] != "optimal":
                fallbacks[i][e["source"]] += 1
            if e.get("slack") is not None:
                slack[i].append(e["slack"])
            if e.get("codec_error") is not None:
                codec[i].append(e["codec_error"])
        elif e["ev"] == "packet":
            recv[e["dst"]][e["fate"]] += 1
    rss = defaultdict(list)
    for p in summary.get("processes", []):
        if p.get("role") == "agent" and p.get("peak_rss_mb") is not None:
            rss[p["id"]].append(p["peak_rss_mb"])
    ids = sorted(set(solves) | set(recv) | set(rss))
    rows = []
    for i in ids:
        fb = fallbacks[i]
        got = recv[i]
        rows.append([str(i), fmt(solves[i]),
                     fmt(sum(fb.values())) + (" (" + ", ".join(f"{html.escape(k)} {v}" for k, v in sorted(fb.items()))
                                              + ")" if fb else ""),
                     fmt(float(np.median(ms[i])) if ms[i] else None, "ms"),
                     fmt(max(ms[i]) if ms[i] else None, "ms"),
                     fmt(max(slack[i]) if slack[i] else None), fmt(max(codec[i]) if codec[i] else None, "m"),
                     f"{fmt(got.get('delivered', 0))} / {fmt(sum(got.values()))}",
                     fmt(max(rss[i]) if rss[i] else None, "MB")])
    return table(["agent", "solves", "fallbacks", "solve p50", "solve max", "slack max", "codec error max",
                  "plans received / sent to it", "peak RSS"], rows)


FAULT_COLOURS = {"kill_agent": "#c62828", "agent_lost": "#ef6c00", "restart_agent": "#2e7d32",
                 "agent_back": "#2e7d32", "stall_supervisor": "#6a1b9a", "kill_supervisor": "#000",
                 "agent_safe_stop": "#f9a825", "partition": "#1565c0", "link_down": "#00838f"}


def fault_timeline(faults: list[dict], sim_time: float, ids: list) -> str:
    """An SVG of the run's faults along simulated time: one lane per agent and one for the network
    and the supervisor; intervals (partitions, links down) as bars, instants as marks."""
    lanes = [f"agent {i}" for i in ids] + ["network / supervisor"]
    width, left, lane_h = 900, 150, 26
    span = max(sim_time, max((f.get("end", f["t"]) for f in faults), default=0.0), 1e-9)
    x = lambda t: left + (width - left - 10) * min(t, span) / span  # noqa: E731
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="timeline" width="{width}" '
             f'height="{lane_h * (len(lanes) + 1) + 10}" font-size="12">']
    for k, name in enumerate(lanes):
        y = lane_h * k + lane_h / 2 + 4
        parts.append(f'<text x="4" y="{y + 4}">{html.escape(name)}</text>'
                     f'<line x1="{left}" x2="{width - 10}" y1="{y}" y2="{y}" stroke="#ccc"/>')
    for f in faults:
        lane = lanes.index(f"agent {f['id']}") if f.get("id") is not None and f"agent {f['id']}" in lanes \
            else len(lanes) - 1
        y = lane_h * lane + lane_h / 2 + 4
        colour = FAULT_COLOURS.get(f["action"], "#555")
        tip = html.escape(", ".join(f"{k} {v}" for k, v in f.items()))
        if "end" in f:
            parts.append(f'<rect class="fault" data-action="{f["action"]}" x="{x(f["t"]):.1f}" y="{y - 7}" '
                         f'width="{max(2.0, x(f["end"]) - x(f["t"])):.1f}" height="14" fill="{colour}" '
                         f'opacity="0.6"><title>{tip}</title></rect>')
        else:
            parts.append(f'<circle class="fault" data-action="{f["action"]}" cx="{x(f["t"]):.1f}" cy="{y}" r="6" '
                         f'fill="{colour}"><title>{tip}</title></circle>')
    axis_y = lane_h * len(lanes) + 12
    for k in range(6):
        t = span * k / 5
        parts.append(f'<text x="{x(t):.1f}" y="{axis_y + 8}" text-anchor="middle">{t:.3g} s</text>')
    parts.append("</svg>")
    return "".join(parts)


def fault_table(faults: list[dict]) -> str:
    """Every fault record: when, what, whom, and the rest of its fields (pids, rejoin time, packets lost)."""
    whom = lambda f: (f"agent {f['id']}" if f.get("id") is not None else  # noqa: E731
                      f"link {f['from']} &rarr; {f['to']}" if "from" in f else
                      html.escape(" | ".join(map(str, f["groups"]))) if "groups" in f else "supervisor")
    shown = {"t", "action", "id", "from", "to", "groups"}
    rows = [[fmt(f["t"], "s"), html.escape(f["action"]), whom(f),
             html.escape(", ".join(f"{k} {v}" for k, v in f.items() if k not in shown))] for f in faults]
    return table(["t", "fault", "where", "details"], rows) if rows else ""


def figures(files: list[Path]) -> str:
    """SVG figure files inline (the page stays one file), each with its caption."""
    out = []
    for p in files:
        svg = p.read_text()
        svg = svg[svg.index("<svg"):]  # drop the XML prolog and doctype
        out.append(f'<figure class="figure" data-figure="{p.stem}">{svg}<figcaption>{p.stem.replace("_", " ")}'
                   f"</figcaption></figure>")
    return "".join(out)


def document(title: str, body: str) -> str:
    return (f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head><body>{body}</body></html>")


def run_page(summary: dict, events: list[dict], formation_target: float | None, figure_files: list[Path]) -> str:
    s = summary
    name = html.escape(str(s.get("scenario")))
    ids = sorted({e["id"] for e in events if e["ev"] == "control"} | {p["id"] for p in s.get("processes", [])
                                                                       if p.get("role") == "agent"})
    faults = s.get("faults") or []
    body = (f"<h1>Run {name}</h1><p class='sub'>seed {fmt(s.get('seed'))}, {html.escape(str(s.get('clock')))} "
            f"clock, {fmt(s.get('n_agents'))} agents, {fmt(s.get('sim_time_s'), 's')} simulated</p>"
            f"{verdicts(s, formation_target)}<h2>Summary</h2>{summary_table(s)}"
            f"<h2>Agents</h2>{agent_table(events, s)}"
            f"<h2>Faults</h2><p>{len(faults)} fault events</p>"
            f"{fault_timeline(faults, s.get('sim_time_s') or 0.0, ids)}{fault_table(faults)}"
            f"<h2>Figures</h2>{figures(figure_files)}")
    return document(f"dnmpc run {s.get('scenario')}", body)


def _separation(r: dict) -> str:
    """A sweep cell's verdict against R_min: no sample below it."""
    if r.get("min_separation") is None:
        return "&ndash;"
    ok = r["min_separation"] >= r["r_min"] and not r.get("collisions")
    return f'<span class="{"pass" if ok else "fail"}">{"PASS" if ok else "FAIL"}</span>'


def sweep_page(grid: dict, rows: list[dict], figure_files: list[Path]) -> str:
    keys = [p["key"] for p in grid["params"]]
    cols = ["cell", *keys, "seed", "status", "min_separation", "collisions", "formation_error.rms_after_settle",
            "packets.delivered", "packets.lost_threshold", "solver_failures", "wall_time_s"]
    units = {"min_separation": "m", "formation_error.rms_after_settle": "m", "wall_time_s": "s"}
    body_rows = [[html.escape(str(r.get(c))) if c in ("status", *keys) else fmt(r.get(c), units.get(c, ""))
                  for c in cols] + [_separation(r)] for r in rows]
    ok = sum(r["status"] == "ok" for r in rows)
    body = (f"<h1>Sweep of {html.escape(str(grid['scenario']))}</h1><p class='sub'>{len(rows)} cells, {ok} ok; "
            f"parameters {html.escape(', '.join(keys))}; seeds {html.escape(str(grid['seeds']))}</p>"
            f"<h2>Figures</h2>{figures(figure_files)}<h2>Cells</h2>"
            f"{table([*map(html.escape, cols), 'separation'], body_rows)}")
    return document(f"dnmpc sweep {grid['scenario']}", body)
