"""Figures of the offline design and the online run (thesis Figs 3.4-3.5, 4.2-4.4, 4.7-4.15)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.design.controllable_set import ellipse_boundary  # noqa: E402


def _ellipse(ax, Qf, a, **kw):
    pts = ellipse_boundary(Qf, a, 200)
    pts = np.vstack([pts, pts[:1]])
    ax.plot(pts[:, 0], pts[:, 1], **kw)


def _box(ax, lo, hi, **kw):
    ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], **kw)


def _tightening(d, inp, out: Path) -> Path:
    """The prediction-error bounds and the tightened constraints."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    steps = np.arange(len(d.rho_x))
    ax1.semilogy(steps, d.rho_x, "o-", label=r"$\rho_{x,l}$")
    ax1.semilogy(steps, np.maximum(d.rho_w, 1e-16), "s-", label=r"$\rho_{w,l}$")
    ax1.set_xlabel("prediction step l")
    ax1.set_title("Prediction-error bounds [3.19]-[3.20]")
    ax1.legend()
    for i, name in enumerate(inp.model.state_names):
        ax2.plot(steps, d.x_hi[:, i], label=f"{name} upper")
        ax2.plot(steps, d.x_lo[:, i], "--", label=f"{name} lower")
    ax2.set_xlabel("prediction step l")
    ax2.set_title(r"Tightened constraints $\tilde X_l$ [3.29]")
    ax2.legend(fontsize=7)
    return save(fig, out / "tightening.png")


def _terminal_set(d, inp, out: Path) -> Path:
    """The terminal region against the vertex DAREs' ellipsoids and M."""
    term = d.terminal
    Qf, a = term.optimised.Qf, inp.terminal_level
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for k, P in enumerate(term.warm.vertex_P):
        _ellipse(ax, P, 1.0, color="0.7", lw=0.8, label="vertex DARE ellipsoids" if k == 0 else None)
    _ellipse(ax, term.warm.Qf, 1.0, color="tab:orange", label="warm start (Alg. 4)")
    _ellipse(ax, Qf, a, color="tab:blue", lw=2, label=r"$X_f$ (Alg. 3)")
    _box(ax, term.M.x_lo, term.M.x_hi, color="tab:red", ls=":", label=f"M (scale {term.scale:.3f})")
    _box(ax, d.x_lo[-1], d.x_hi[-1], color="k", ls="--", label=r"$\tilde X_{Np}$")
    ax.set_title("Terminal region [4.27]-[4.33]")
    ax.legend(fontsize=7)
    ax.set_xlabel(inp.model.state_names[0])
    ax.set_ylabel(inp.model.state_names[1])
    return save(fig, out / "terminal_set.png")


def _x_mpc(d, inp, out: Path) -> Path:
    """The controllable sets and X_MPC."""
    term = d.terminal
    Qf, a = term.optimised.Qf, inp.terminal_level
    fig, ax = plt.subplots(figsize=(5.5, 5))
    _ellipse(ax, Qf, a, color="tab:blue", lw=2, label=r"$X_f$")
    colours = plt.cm.viridis(np.linspace(0, 1, len(d.sets)))
    for k, (s, c) in enumerate(zip(d.sets, colours, strict=True)):
        ok = ~np.isnan(s.preimages[:, 0])
        pts = s.preimages[ok]
        ax.plot(*np.vstack([pts, pts[:1]]).T, ".-", color=c, label=f"$C_{k + 1}$")
    _box(ax, inp.model.x_lower, inp.model.x_upper, color="k", ls="--", label="X")
    ax.set_title(r"Controllable sets and $X_{MPC}$ [4.53]" + f"  ($\\bar d$ = {d.c1.d_bar:.3g})")
    ax.legend(fontsize=7)
    return save(fig, out / "x_mpc.png")


def _online(d, inp, out: Path, online_res) -> Path:
    """Algorithm 1 online: states, phase plane, control, cost."""
    term = d.terminal
    Qf, a = term.optimised.Qf, inp.terminal_level
    x = online_res.trajectory(0)
    u = online_res.inputs[0]
    t = online_res.T * np.arange(len(x))
    fig, axs = plt.subplots(2, 2, figsize=(10, 7))
    axs[0, 0].plot(t, x)
    axs[0, 0].set_title("states")
    axs[0, 0].legend(inp.model.state_names)
    axs[0, 1].plot(x[:, 0], x[:, 1], "k-", lw=1)
    axs[0, 1].plot(*x[0], "ko")
    _ellipse(axs[0, 1], Qf, a, color="tab:blue", label=r"$X_f$")
    _box(axs[0, 1], d.x_lo[1], d.x_hi[1], color="k", ls="--", label=r"$\tilde X_1$")
    _box(axs[0, 1], inp.model.x_lower, inp.model.x_upper, color="tab:red", ls=":", label="X")
    axs[0, 1].set_title("phase plane")
    axs[0, 1].legend(fontsize=7)
    axs[1, 0].step(t[:-1], u, where="post")
    axs[1, 0].axhline(inp.model.u_upper[0], color="tab:red", ls=":")
    axs[1, 0].axhline(inp.model.u_lower[0], color="tab:red", ls=":")
    axs[1, 0].set_title("control")
    axs[1, 1].semilogy(t[:-1], np.maximum(online_res.costs[0], 1e-16))
    axs[1, 1].set_title("optimal cost $V_t$")
    for ax in axs.flat:
        ax.grid(alpha=0.3)
    return save(fig, out / "online.png")


def write_figures(d, inp, online_res, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = [_tightening(d, inp, out), _terminal_set(d, inp, out), _x_mpc(d, inp, out)]
    if online_res is not None:
        files.append(_online(d, inp, out, online_res))
    return files


def save(fig, path: Path) -> Path:
    """Write a figure (PNG or SVG by the path's suffix) and free it (shared by the design and run reports)."""
    fig.tight_layout()
    with plt.rc_context({"svg.fonttype": "none"}):  # SVG text stays text: smaller, searchable
        fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_fleet_figure(reports: list[dict], out: Path) -> Path:
    """Prediction-error bounds of every agent: own (rho_x) and neighbours' (rho_w) [5.30]-[5.33]."""
    out.mkdir(parents=True, exist_ok=True)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for r in reports:
        ax1.plot(r["rho_x"], "o-", ms=3, label=f"agent {r['id']}")
        ax2.plot(r["rho_w"], "o-", ms=3, label=f"agent {r['id']} (tail from {r['delay']['tail_from_step']})")
    ax1.set_title(r"$\rho_{x,l}$ [5.30]")
    ax2.set_title(r"$\rho_{w,l}$ with compression and delay tail [5.31]-[5.33]")
    for ax in (ax1, ax2):
        ax.set_xlabel("prediction step l")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    return save(fig, out / "fleet_tightening.png")
