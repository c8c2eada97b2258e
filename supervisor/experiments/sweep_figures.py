"""Figures of a sweep: per parameter, min separation, collision rate, formation error and packets lost.

Points are means over seeds (and over the other parameters' values) with the
individual runs drawn faintly; the collision rate carries a 95 % Wilson
interval over the runs at each value. Where the parameter is a delay, the
threshold Delta_bar = R_min / v_max [5.23] is marked.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on servers and in CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import binomtest  # noqa: E402

from supervisor.reports.design_figures import save  # noqa: E402


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n (no runs: nothing is known)."""
    if n == 0:
        return 0.0, 1.0
    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _lost_fraction(r: dict) -> float | None:
    lost = sum(r.get(f"packets.{k}") or 0 for k in ("lost_threshold", "lost_random", "lost_link"))
    total = lost + (r.get("packets.delivered") or 0)
    return lost / total if total else None


def plot_sweep(rows: list[dict], keys: list[str], path: Path) -> Path:
    ok = [r for r in rows if r["status"] == "ok"]
    fig, axes = plt.subplots(len(keys), 4, figsize=(15, 3.4 * len(keys)), squeeze=False)
    for row_axes, key in zip(axes, keys, strict=True):
        by = defaultdict(list)
        for r in ok:  # an array or table value (a slot, a delay model) is labelled by its JSON
            v = r[key]
            by[v if isinstance(v, int | float | str) else json.dumps(v)].append(r)
        values = list(by)
        numeric = all(isinstance(v, int | float) for v in values)
        xs = sorted(values) if numeric else values
        pos = {v: (float(v) if numeric else i) for i, v in enumerate(xs)}
        panels = [("min separation", lambda r: r["min_separation"]),
                  ("collision rate", None),
                  ("formation error (RMS after settling)", lambda r: r["formation_error.rms_after_settle"]),
                  ("packets lost (fraction)", _lost_fraction)]
        for ax, (title, get) in zip(row_axes, panels, strict=True):
            if get is None:
                rate = [sum((r["collisions"] or 0) > 0 for r in by[v]) / len(by[v]) for v in xs]
                ci = [wilson(sum((r["collisions"] or 0) > 0 for r in by[v]), len(by[v])) for v in xs]
                ax.errorbar([pos[v] for v in xs], rate, yerr=np.array([[p - lo, hi - p] for p, (lo, hi)
                                                                      in zip(rate, ci, strict=True)]).T,
                            fmt="o-", capsize=3)
                ax.set_ylim(-0.05, 1.05)
            else:
                for v in xs:
                    ys = [get(r) for r in by[v] if get(r) is not None]
                    ax.plot([pos[v]] * len(ys), ys, ".", color="0.6")
                means = [np.mean([get(r) for r in by[v] if get(r) is not None] or [np.nan]) for v in xs]
                ax.plot([pos[v] for v in xs], means, "o-")
            if title == "min separation" and ok:
                ax.axhline(ok[0]["r_min"], color="r", ls="--", lw=1, label="R_min")
            if numeric and "delay" in key and ok:
                ax.axvline(ok[0]["delta_bar"], color="k", ls=":", lw=1, label="Delta_bar [5.23]")
            if not numeric:
                ax.set_xticks(range(len(xs)), [str(v) for v in xs])
            ax.set_xlabel(key)
            ax.set_title(title)
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
    n_seeds = len({r["seed"] for r in ok})
    fig.suptitle(f"sweep: {len(ok)} runs of {len(rows)} finished, {n_seeds} seeds per value")
    return save(fig, path)
