"""The offline design's reports as text (`dnmpc design` without --json)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def design_text(r: dict, folder: Path) -> str:
    """Algorithm 1's design of a single system: one line per stage."""
    return "\n".join([
        f"design of {r['scenario']}",
        f"  Lipschitz   L_fx {r['lipschitz']['L_fx']:.4g}  L_fu {r['lipschitz']['L_fu']:.4g}  "
        f"L_fw {r['lipschitz']['L_fw']:.4g}  L_gw {r['lipschitz']['L_gw']:.4g}",
        f"  tightening  rho_x,Np {r['rho_x'][-1]:.3g}  rho_w,Np {r['rho_w'][-1]:.3g}",
        f"  M           scale {r['M']['scale']:.3f} of the stated M: |x| <= {np.round(r['M']['x_max'], 4)}, "
        f"|u| <= {np.round(r['M']['u_max'], 4)}",
        f"  terminal    volume {r['terminal']['volume_warm']:.3g} (warm start alone {r['terminal']['volume_cold']:.3g})"
        f"  max vertex spectral radius {r['terminal']['vertex_spectral_radius_max']:.4f}",
        f"  feasibility lhs {r['feasibility']['lhs']:.3g} <= d_bar {r['feasibility']['d_bar']:.3g}: "
        f"{'holds' if r['feasibility']['holds'] else 'FAILS'}",
        "  timings     " + ", ".join(f"{k} {v:.2f} s" for k, v in r["timings_s"].items()),
        *([f"  online      {r['online']['steps']} steps, compute {r['online']['compute_s']:.2f} s, "
           f"violations {r['online']['violations']}, settled within {r['online']['settled_radius']:.2g}"]
          if "online" in r else []),
        f"  figures     {folder}",
    ])


def fleet_design_text(result: dict) -> str:
    """Algorithm 8 per agent, and the graph checks of Theorem 5.5.3."""
    graph = result["graph"]
    lines = [f"design of {result['scenario']}: Delta_bar {result['delta_bar_s']:.3g} s; graph strongly "
             f"connected {graph['strongly_connected']}, spanning tree from the leader "
             f"{graph['spanning_tree_from_leader']}"]
    for r in result["agents"]:
        lines.append(f"  agent {r['id']}: G = {r['neighbours']}, L_fx {r['lipschitz']['L_fx']:.4g}, "
                     f"L_gw {r['lipschitz']['L_gw']:.4g}, tail from step {r['delay']['tail_from_step']}, "
                     f"rho_x,Np {r['rho_x'][-1]:.3g}, rho_w,Np {r['rho_w'][-1]:.3g}")
    return "\n".join(lines)
