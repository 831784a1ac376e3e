"""Run reports: the summary table printed at the end of ``imrl-run`` and the contact sheet PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.sim.metrics import RunMetrics, ScoopResult


def scoop_table(scoops: list[ScoopResult], metrics: RunMetrics | None) -> str:
    head = (
        f"{'scoop':>5}  {'outcome':<16}{'scooped':>8}{'% bowl':>8}{'spilled':>8}{'F bowl N':>9}{'arm hit':>8}"
        f"{'time s':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in scoops:
        lines.append(
            f"{r.index + 1:>5}  {r.outcome:<16}{r.scooped_count:>8}{100 * r.scooped_fraction:>8.2f}"
            f"{r.spilled_count:>8}{r.max_spoon_bowl_force_n:>9.1f}{'yes' if r.arm_contact else 'no':>8}"
            f"{r.duration_s:>7.1f}"
        )
    if metrics is not None:
        lines.append("-" * len(head))
        lines.append(
            f"SUR {100 * metrics.sur:.0f}%   SFR {100 * metrics.sfr:.0f}%   "
            f"collisions {100 * metrics.collision_rate:.0f}%"
            f"   AFS {100 * metrics.afs:.2f}% of the bowl's volume after {metrics.scoops} scoops"
        )
    return "\n".join(lines)


def write_contact_sheet(
    frames: list[tuple[str, dict[str, NDArray[np.uint8]]]], path: Path, max_columns: int = 12
) -> Path | None:
    """A grid: wrist camera on top, environment camera below, one column per captured moment
    (with more moments than ``max_columns``, the held spoon of each scoop, evenly spread)."""
    if not frames:
        return None
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    if len(frames) > max_columns:  # many scoops: one column per scoop (the spoon, held), evenly spread
        held = [f for f in frames if "held" in f[0]] or frames
        pick = np.linspace(0, len(held) - 1, min(max_columns, len(held))).round().astype(int)
        frames = [held[i] for i in sorted(set(pick.tolist()))]
    n = len(frames)
    fig, axes = plt.subplots(2, n, figsize=(2.2 * n, 4.6), squeeze=False)
    for j, (label, imgs) in enumerate(frames):
        for i, cam in enumerate(("wrist_cam", "env_cam")):
            ax = axes[i, j]
            ax.imshow(imgs[cam])
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(cam, fontsize=8)
        axes[0, j].set_title(label, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
