"""The plot ``imrl-safety-check --plots`` draws for each scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from imrl_ctrl.scenario import ScenarioReport


def plot_report(rep: ScenarioReport, path: Path) -> None:
    """A PNG of one scenario: the commanded (solid) and measured (dotted) joint positions over
    time, braking and holding shaded, each intervention marked by its stage, and the verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = rep.series
    fig, ax = plt.subplots(figsize=(9, 4))
    t, q, mode = s.get("t", np.zeros(0)), s.get("q", np.zeros((0, 6))), s.get("mode", np.zeros(0))
    if len(t):
        t = t - t[0]
        for j in range(6):
            ax.plot(t, q[:, j], lw=1.2, label=f"q{j}")
        for code, color, label in ((1, "tab:red", "braking"), (2, "tab:gray", "holding")):
            on = mode == code
            if on.any():
                ax.fill_between(
                    t, 0, 1, where=on, color=color, alpha=0.15, transform=ax.get_xaxis_transform(), label=label
                )
        t0 = s["t"][0]
        colors = {"validate": "tab:orange", "level_ik": "tab:green", "certify": "tab:red", "watchdog": "tab:purple"}
        for ti, stage in s.get("interventions", []):
            ax.axvline(ti - t0, color=colors.get(stage, "k"), lw=0.6, alpha=0.6)
    tm, qm = s.get("t_measured", np.zeros(0)), s.get("q_measured", np.zeros((0, 6)))
    if len(tm) and len(t):
        for j in range(6):
            ax.plot(tm - s["t"][0], qm[:, j], lw=0.8, ls=":", color=f"C{j}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint position [rad] (solid commanded, dotted measured)")
    verdict = "PASS" if rep.ok else "FAIL"
    ax.set_title(f"{rep.name}: {verdict}, final state {rep.final_state} (lines: interventions by stage)", fontsize=10)
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_clearances(reports: list[dict[str, Any]], margin_m: float, path: Path) -> None:
    """A PNG of the suite: per scenario, the smallest spoon clearance on the commanded setpoints
    (the layer's model) against the measured one (the oracle), with the margin the measured robot
    must keep. Scenarios whose spoon never came within the oracle's cutoff are left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [
        (r["name"], r["commanded"].get("spoon_clearance_m"), r["measured"]["spoon_clearance_m"])
        for r in reports
        if isinstance(r["measured"]["spoon_clearance_m"], float)
    ]
    fig, ax = plt.subplots(figsize=(9, 0.32 * max(len(rows), 3) + 1.2))
    y = np.arange(len(rows))
    cmd = [float(c) * 1e3 if isinstance(c, float) else np.nan for _, c, _ in rows]
    meas = [m * 1e3 for _, _, m in rows]
    ax.barh(y - 0.2, cmd, height=0.4, label="commanded (layer's model)", color="tab:blue")
    ax.barh(y + 0.2, meas, height=0.4, label="measured (oracle, MuJoCo)", color="tab:orange")
    ax.axvline(margin_m * 1e3, color="tab:red", lw=1.2, label=f"margin {margin_m * 1e3:g} mm")
    ax.set_yticks(y, [n for n, _, _ in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("smallest spoon clearance to bowl and table [mm]")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("Spoon clearance per scenario: commanded against measured", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
