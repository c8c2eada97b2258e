"""summary.json of a run (ARCHITECTURE.md), from the supervisor's counters and the event log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bus.codecs import codec_from_spec
from supervisor.reports import manoeuvres
from supervisor.reports.summary_schema import PartialSummary, Process, Summary, read_summary
from supervisor.runtime.recorder import read_events
from supervisor.scenario.resolve import settings

SETTLE_FRACTION = 0.3  # formation error "after settling": the last 70 % of the run


def formation_errors(events: list[dict], scenario) -> np.ndarray:
    """|p_i - (p_leader + slot_i(t))| per recorded state (rows) and slot-keeping follower (columns),
    with the slots in force at each time (reconfigurations)."""
    leader, schedule = scenario.leader, scenario.slot_schedule()
    keepers = [a.id for a in scenario.agents if scenario.keeps_slot(a)]
    if leader is None or not keepers:
        return np.zeros((0, 0))
    rows = []
    for e in events:
        if e["ev"] != "state":
            continue
        slots = next(s for start, s in reversed(schedule) if start <= e["t"] + 1e-9)
        x = {int(k): np.asarray(v) for k, v in e["x"].items()}
        rows.append([np.linalg.norm(x[i][:2] - (x[leader][:2] + slots[i])) for i in keepers])
    return np.array(rows)


def small_gain_margins(events: list[dict], scenario) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """V^i_t - max_j gamma_ij(V^j_t) [5.62] at each of i's instants, V^j_t being j's latest cost
    at or before t (agents sample on their own clocks, so instants differ).

    gamma_ij [5.91] with L_gw of the constant-velocity information model, and
    L_qw = lambda_max(S^ij) L_gw^2 |w|max [5.90] with |w|max the largest
    distance between neighbours' positions seen in the run (decisions D16).
    """
    from agents.design.fleet import information_lipschitz
    from agents.design.small_gain import GainConstants, gain

    costs: dict[int, dict[float, float]] = {}
    for e in events:
        if e["ev"] == "control" and e["cost"] is not None:
            costs.setdefault(e["id"], {})[round(e["t"], 6)] = e["cost"]
    states = [{int(k): np.asarray(v) for k, v in e["x"].items()} for e in events if e["ev"] == "state"]
    w_max = max((np.linalg.norm(s[a][:2] - s[b][:2]) for s in states for a in s for b in s), default=0.0)
    d = scenario.defaults
    Q = np.diag(d.Q)
    out = {}
    for i, js in scenario.receives_from().items():
        if not js or i not in costs:
            continue
        own = settings(scenario, i)
        T, Np = own.T, own.Np
        L_gw = information_lipschitz(T)
        lam_S = float(np.linalg.eigvalsh(scenario.cooperation_weight(i)).max())
        c = GainConstants(k=d.small_gain_k, L_gw=L_gw, L_qw=lam_S * L_gw**2 * w_max, Np=Np)
        lam_min = float(np.linalg.eigvalsh(Q).min())
        held = {j: (np.array(sorted(costs.get(j, {}))), np.array([costs[j][t] for t in sorted(costs.get(j, {}))]))
                for j in js}
        times, rows = [], []
        for t in sorted(costs[i]):
            latest = []
            for tj, vj in held.values():
                k = np.searchsorted(tj, t + 1e-9) - 1
                if k < 0:
                    break
                latest.append(vj[k])
            else:
                times.append(t)
                rows.append(costs[i][t] - max(float(gain(c, v, lam_min)) for v in latest))
        out[i] = (np.array(times), np.array(rows))
    return out


def _small_gain(events, scenario, out: Path) -> dict:
    series = small_gain_margins(events, scenario)
    # the margins over time, for the report's figure (Fig. 5.16); the summary keeps their verdicts
    (out / "small_gain.json").write_text(json.dumps(
        {str(i): {"t": t.tolist(), "margin": m.tolist()} for i, (t, m) in series.items()}) + "\n")
    margins = {i: m for i, (_, m) in series.items()}
    leader = scenario.leader
    if not margins:
        return {"leader": leader, "min_margin": None, "holds": None, "leader_min_margin": None, "leader_holds": None}
    all_m = np.concatenate([m for m in margins.values() if len(m)]) if any(len(m) for m in margins.values()) else []
    lead = margins.get(leader, np.array([]))
    return {"leader": leader,
            "min_margin": float(np.min(all_m)) if len(all_m) else None,
            "holds": bool(len(all_m) and np.min(all_m) > 0),  # strictly, at every instant [5.62]
            "fraction_holding": float(np.mean(np.asarray(all_m) > 0)) if len(all_m) else None,
            "leader_min_margin": float(lead.min()) if len(lead) else None,
            "leader_holds": bool(len(lead) and lead.min() > 0),  # what Example 5.6.2 expects
            "leader_fraction_holding": float(np.mean(lead > 0)) if len(lead) else None,
            "k": scenario.defaults.small_gain_k}


NETWORK_FAULTS = ("partition", "link_down")  # from the scenario, or requested live


def _lost_link(f: dict, lost: list[dict]) -> int:
    """Packets a network fault cost: lost_link within its interval (on its link, for a link_down)."""
    on_link = lambda e: f["action"] != "link_down" or (e["src"], e["dst"]) == (f["from"], f["to"])  # noqa: E731
    return sum(f["t"] <= e["t"] < f["end"] and on_link(e) for e in lost)


def faults(events: list[dict], scenario, core_faults: list[dict]) -> list[dict]:
    """Faults as the supervisor saw them (process faults, and network faults requested live), and the
    scenario's network faults, each network fault with the packets it cost, by time."""
    lost = [e for e in events if e["ev"] == "packet" and e["fate"] == "lost_link"]
    scheduled = [{"t": p.start, "action": "partition", "end": p.end, "groups": p.groups}
                 for p in scenario.network.partitions]
    scheduled += [{"t": a, "action": "link_down", "end": b, "from": ln.src, "to": ln.dst}
                  for ln in scenario.network.links for a, b in ln.down]
    out = [{**f, "lost_link": _lost_link(f, lost)} if f["action"] in NETWORK_FAULTS else f
           for f in [*core_faults, *scheduled]]
    return sorted(out, key=lambda f: f["t"])


def derived(out: Path, scenario, events: list[dict], process_faults: list[dict]) -> dict:
    """The summary's fields computed from the event log and the scenario (and small_gain.json)."""
    fe = formation_errors(events, scenario)
    after = fe[int(SETTLE_FRACTION * len(fe)):] if len(fe) else fe
    packets = [e for e in events if e["ev"] == "packet"]
    # [5.19] per packet against the raw float64 of every plan it carries (a relayed leader plan too)
    raw = sum(8 * e["n"] * e["np"] * e["plans"] for e in packets)
    return {
        "formation_error": {"final": float(fe[-1].max()) if len(fe) else None,
                            "rms_after_settle": float(np.sqrt(np.mean(after**2))) if len(after) else None},
        "compression": {"codec": codec_from_spec(scenario.codec).spec,
                        "ratio": 1.0 - sum(e["bytes"] for e in packets) / raw if packets else None},
        "small_gain": _small_gain(events, scenario, out),
        "faults": faults(events, scenario, process_faults),
        "goals": manoeuvres.goals(events, scenario),
        "fallbacks": manoeuvres.fallbacks(events, scenario),
        "slack": manoeuvres.slacks(events),
        "codec_guard": manoeuvres.codec_guard(events, scenario),
    }


def write_summary(out: Path, scenario, seed: int, clock: str, core: dict, processes: list[dict]) -> Summary:
    """The supervisor's summary of a finished run: its counters and what derives from the log."""
    events = read_events(out / "events.jsonl")
    d = derived(out, scenario, events, core["faults"])
    d["compression"]["max_error"] = core["codec_max_error"]
    summary = Summary(
        scenario=scenario.name, seed=seed, clock=clock, n_agents=len(scenario.agents),
        **{k: core[k] for k in ("sim_time_s", "wall_time_s", "min_separation", "r_min", "collisions",
                                "constraint_violations", "packets", "delay_s", "solve_ms", "solver_failures",
                                "solves", "deadline_misses", "authenticated", "rejected")},
        clock_sync={"offset_error_max": core["clock_offset_error_max"]}, **d, processes=processes,
        network_real=core.get("network_real"))  # a cluster run's
    summary.write(out / "summary.json")
    return summary


def merged_faults(faults: list[dict], actions: list[dict], safe_stops: list[dict]) -> list[dict]:
    """The supervisor's fault records with the pids the launcher killed and started, and the
    agents' safe stops, by time."""
    done = {k: [a for a in actions if a["action"] == k] for k in ("kill_agent", "restart_agent")}
    out = []
    for f in faults:
        f = dict(f)
        mine = done.get(f["action"])
        match = next((a for a in mine or [] if a["id"] == f.get("id")), None)
        if match is not None:
            mine.remove(match)
            f["pid"] = match["pid"]
        out.append(f)
    return sorted(out + safe_stops, key=lambda f: f["t"])


def finish_summary(out: Path, name: str, seed: int, clock: str, processes: list[dict], actions: list[dict],
                   safe_stops: list[dict]) -> None:
    """The launcher's side: every process (restarted ones too) and the pids of the faults it carried
    out; without a summary (the supervisor died), what the event log knows, marked incomplete."""
    path = out / "summary.json"
    if path.exists():
        summary = read_summary(path)
    elif (out / "events.jsonl").exists():
        events = read_events(out / "events.jsonl")
        summary = PartialSummary(
            scenario=name, seed=seed, clock=clock, processes=[],
            sim_time_s=max((e["t"] for e in events if "t" in e), default=0.0),
            faults=[{k: v for k, v in e.items() if k != "ev"} for e in events if e["ev"] == "fault"])
    else:
        return
    summary.faults = merged_faults(summary.faults, actions, safe_stops)
    summary.processes = [Process(**p) for p in processes]
    summary.write(path)


def regenerate(out: Path) -> Summary | PartialSummary | None:
    """Recompute the derived fields of a run's summary from its event log and the scenario copy the
    supervisor left (`dnmpc report`); the counters only the supervisor kept stay as they were."""
    from supervisor.scenario.files import load_any

    path = out / "summary.json"
    scen = next((out / f for f in ("scenario.toml", "scenario.json") if (out / f).exists()), None)
    if not path.exists() or scen is None or not (out / "events.jsonl").exists():
        return None
    summary = read_summary(path)
    if not summary.complete:  # the supervisor was killed: nothing to recompute against
        return summary
    # the supervisor's records: process faults and live requests (the scenario's are derived again)
    process_faults = [f for f in summary.faults if f["action"] not in NETWORK_FAULTS or f.get("requested")]
    d = derived(out, load_any(scen), read_events(out / "events.jsonl"), process_faults)
    d["compression"]["max_error"] = summary.compression.max_error
    summary = Summary.model_validate({**summary.model_dump(), **d})
    summary.write(path)
    return summary
