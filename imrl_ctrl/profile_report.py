"""What ``imrl-profile`` measured, as distributions: percentiles, the markdown table, the plots.

A latency is never a mean here: every figure is p50 / p90 / p99 / p99.9 / max of a measured
distribution, next to its budget.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from imrl_ctrl.realtime import PlanRecord

FloatArray = NDArray[np.float64]
PCTS = (("p50", 50.0), ("p90", 90.0), ("p99", 99.0), ("p999", 99.9))


def percentiles(x: FloatArray | list[float], scale: float = 1.0) -> dict[str, float]:
    """p50, p90, p99, p999, max and n of ``x`` times ``scale`` (NaN when empty)."""
    a = np.asarray(x, dtype=np.float64) * scale
    if a.size == 0:
        return {**{k: math.nan for k, _ in PCTS}, "max": math.nan, "n": 0}
    out = {k: float(np.percentile(a, q)) for k, q in PCTS}
    out["max"] = float(a.max())
    out["n"] = int(a.size)
    return out


#: (key in profile.json, row label, unit, budget or None, what the budget is)
ROWS: tuple[tuple[str, str, str, float | None, str], ...] = (
    ("servo_tick_us", "servo tick compute (sample, checks, command)", "us", 100.0, "p99 <= 100 us"),
    ("lateness_ms", "servo tick lateness", "ms", 0.5, "p99 <= 0.5 ms"),
    ("physics_ms", "physics per servo tick (sim: MuJoCo stepping)", "ms", None, ""),
    ("certify_ms", "plan + certify per target (with validation, level IK)", "ms", 30.0, "p99 <= 30 ms"),
    ("level_ik_ms", "level IK (targets it ran on)", "ms", None, ""),
    ("render_ms", "rendering both cameras", "ms", None, ""),
    ("act_ms", "policy act()", "ms", None, ""),
    ("reaction_ms", "reaction: observation -> first setpoint of its segment", "ms", 150.0, "p99 <= 150 ms"),
)


def markdown(profile: dict[str, Any]) -> str:
    """The table of profile.md (and the README)."""

    def f(v: float) -> str:
        return "-" if not math.isfinite(v) else (f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}")

    lines = [
        f"backend {profile['backend']}, policy {profile['policy']}, food {profile['food']}, safety "
        f"{profile['safety']}, stress {profile['stress']}, {profile['duration_s']:.1f} s, {profile['ticks']} servo "
        f"ticks, missed deadlines {profile['missed_deadlines']} ({100 * profile['missed_deadline_fraction']:.3f} %), "
        f"fault: {profile['fault'] or 'none'}; physics real-time factor {profile['physics_realtime_factor']:.2f}; "
        f"servo process: {profile['servo_process_summary']}",
        "",
        "| stage | unit | p50 | p90 | p99 | p99.9 | max | n | budget |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, label, unit, _, budget in ROWS:
        s = profile.get(key)
        if not s:
            continue
        vals = " | ".join(f(s[k]) for k in ("p50", "p90", "p99", "p999", "max"))
        lines.append(f"| {label} | {unit} | {vals} | {s['n']} | {budget} |")
    lines += ["", "| bare library call | p50 us | p99 us | stage / floor at p50 |", "|---|---|---|---|"]
    for name, s in profile["bare_us"].items():
        ratio = profile["ratios"].get(name)
        shown = "" if ratio is None or not math.isfinite(ratio) else f"{ratio:.1f}x"
        lines.append(f"| {name} | {f(s['p50'])} | {f(s['p99'])} | {shown} |")
    sp = profile.get("slowest_plans") or {}
    if sp:
        lines += ["", "| plans (plans.csv) | n | plan ms | validate ms | level IK ms | timing ms | certify ms | "
                  "configurations checked | on the path | on the stops | tick by tick |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for key, label in (("all", "all"), ("slowest", f"the slowest (>= p{100 * sp['quantile']:g}, "
                                                      f"{f(sp['cut_ms'])} ms)")):
            m = sp[key]
            parts = " | ".join(f(m[k]) if k in m else "-" for k in ("path_checks", "stop_checks", "fine_checks"))
            lines.append(f"| {label} | {m['plans']} | {f(m['plan_ms'])} | {f(m['validate_ms'])} | "
                         f"{f(m['level_ik_ms'])} | {f(m['timing_ms'])} | {f(m['certify_ms'])} | {f(m['samples'])} | "
                         f"{parts} |")  # fmt: skip
    return "\n".join(lines) + "\n"


PLAN_COLUMNS = ("t_s", "plan_ms", "validate_ms", "level_ik_ms", "timing_ms", "certify_ms", "samples", "path_checks",
                "stop_checks", "fine_checks", "outcome")  # fmt: skip


def write_plans_csv(path: Path, log: Sequence[PlanRecord]) -> Path:
    """plans.csv: one row per plan, its wall time and the layer's stages in it (PLAN_COLUMNS)."""
    import csv

    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(PLAN_COLUMNS)
        for r in log:
            w.writerow([f"{r.t:.4f}", f"{1e3 * r.wall_s:.3f}", f"{1e3 * r.validate_s:.3f}", f"{1e3 * r.level_ik_s:.3f}",
                        f"{1e3 * r.timing_s:.3f}", f"{1e3 * r.certify_s:.3f}", r.samples, r.path_checks,
                        r.stop_checks, r.fine_checks, r.outcome])  # fmt: skip
    return path


def slowest_plans(log: Sequence[PlanRecord], quantile: float = 0.99) -> dict[str, Any]:
    """Where the slowest plans (at or over the ``quantile`` of plan time) spend it, against all plans:
    the mean of each stage [ms] and of the configurations checked (profile.json's ``slowest_plans``)."""
    if not log:
        return {}
    ms = {k: np.array([getattr(r, f"{k}_s") for r in log]) * 1e3
          for k in ("wall", "validate", "level_ik", "timing", "certify")}  # fmt: skip
    counts = {k: np.array([getattr(r, k) for r in log], dtype=float)
              for k in ("samples", "path_checks", "stop_checks", "fine_checks")}  # fmt: skip
    cut = float(np.quantile(ms["wall"], quantile))
    slow = ms["wall"] >= cut

    def means(mask: NDArray[np.bool_]) -> dict[str, float]:
        return {**{("plan_ms" if k == "wall" else f"{k}_ms"): float(v[mask].mean()) for k, v in ms.items()},
                **{k: float(v[mask].mean()) for k, v in counts.items()}, "plans": int(mask.sum())}  # fmt: skip

    return {"quantile": quantile, "cut_ms": cut, "slowest": means(slow), "all": means(np.ones_like(slow))}


def plot(profile: dict[str, Any], series: dict[str, FloatArray], plans: FloatArray, out: Path) -> list[Path]:
    """``latency.png``: histograms with each budget marked; ``timeline.png``: lateness over the run
    with the plans (certifications) marked. ``series``: the raw samples by profile key (in the key's
    unit); ``plans``: (n, 3) time [s], plan time [ms], accepted (1) or not (0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [r for r in ROWS if r[0] in series and np.asarray(series[r[0]]).size]
    cols = 3
    rows = max(1, math.ceil(len(keys) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, (key, label, unit, budget, _) in zip(axes.ravel(), keys, strict=False):
        x = np.asarray(series[key])
        ax.hist(x, bins=80, color="#4477aa", log=True)
        p99 = profile[key]["p99"]
        ax.axvline(p99, color="#222222", ls=":", lw=1, label=f"p99 {p99:.3g}")
        if budget is not None:
            ax.axvline(budget, color="#cc3311", lw=1.5, label=f"budget {budget:g}")
        ax.set_title(label, fontsize=8)
        ax.set_xlabel(unit)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(keys) :]:
        ax.axis("off")
    fig.suptitle(
        f"imrl-profile: {profile['backend']}, {profile['policy']}, food {profile['food']}, stress {profile['stress']}",
        fontsize=10,
    )
    fig.tight_layout()
    p1 = out / "latency.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(11, 3.6))
    t = np.asarray(series["t_s"])
    ax.plot(t - t[0] if t.size else t, series["lateness_ms"], lw=0.5, color="#4477aa", label="servo lateness [ms]")
    ax.axhline(1.0, color="#cc3311", lw=1, label="late: half a period (1 ms)")
    if plans.size and t.size:
        ok = plans[:, 2] > 0.5
        ax.vlines(plans[ok, 0] - t[0], 0, -0.1, color="#228833", lw=0.6, label="plan + certify (committed)")
        ax.vlines(plans[~ok, 0] - t[0], 0, -0.2, color="#ee7733", lw=0.8, label="plan refused or rejected")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ms")
    ax.set_title("servo lateness over the run, and the certifications (ticks below the axis)")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    p2 = out / "timeline.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]
