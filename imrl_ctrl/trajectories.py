"""Spoon-tip paths, as the paper's Fig. 5 shows them: what the simulated robot did, seen from above.

``tip_path_mm`` turns the measured joint angles of an episode (the servo's telemetry, not the
commanded setpoints) into the tip's path in the bowl frame (origin at the bowl's centre on the
table, x and y as the robot base's, millimetres), at the policy rate. ``imrl-eval`` keeps it in each
episode record; ``write_trajectory_plot`` draws them per policy (columns) and group (rows: seen,
unseen), over each bowl's inner wall, next to eval.json as ``trajectories.png``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.config import spec_label

if TYPE_CHECKING:
    from imrl_ctrl.eval_store import EpisodeRecord
    from imrl_ctrl.sim.bowls import BowlGeometry

#: episodes drawn per condition and policy at most (more hide each other)
MAX_PATHS = 10


def tip_path_mm(
    q_measured: NDArray[np.float64], bowl_origin_m: NDArray[np.float64], every: int
) -> tuple[tuple[float, float, float], ...]:
    """The tip (x, y, z) [mm, 0.1 mm steps] in the bowl frame at every ``every``-th row of the measured
    joint angles ``q_measured`` (N, 6) [rad]."""
    from imrl_ctrl.sim.robot import T_TOOL0_TIP, fk_tool0

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    q = np.asarray(q_measured, dtype=np.float64)[::every]
    pts = [(fk_tool0(qi) @ T_TOOL0_TIP)[:3, 3] - bowl_origin_m for qi in q if np.all(np.isfinite(qi))]
    return tuple((round(1e3 * p[0], 1), round(1e3 * p[1], 1), round(1e3 * p[2], 1)) for p in pts)


@functools.lru_cache(maxsize=64)
def _bowl(name: str) -> BowlGeometry | None:
    """The bowl of that config name, for its inner wall and rim; None when it cannot be loaded."""
    from imrl_ctrl.config import ConfigError, load_bowl
    from imrl_ctrl.sim.bowls import make_bowl

    try:
        return make_bowl(load_bowl(name))
    except (ConfigError, ValueError, OSError):
        return None


def _outline_mm(geo: BowlGeometry) -> NDArray[np.float64]:
    """The bowl's inner wall (K + 1, 2) [mm], closed."""
    v = 1e3 * geo.polygon_vertices_xy(geo.inner_apothem_m)
    return np.vstack([v, v[:1]])


def write_trajectory_plot(
    records: Sequence[EpisodeRecord], policies: Sequence[str], labels: dict[str, str], path: Path, title: str
) -> Path | None:
    """trajectories.png: rows seen / unseen, columns the policies; each panel the tip paths from above
    (one colour per condition, at most MAX_PATHS episodes each) over the bowls' inner walls, the
    part of each path below the rim drawn solid. None when no record has a path."""
    groups = [g for g in ("seen", "unseen") if any(r.group == g and r.tip_path_mm for r in records)]
    if not groups:
        return None
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    conds = list(dict.fromkeys((r.group, r.bowl, r.food) for r in records if r.group in groups))
    cmap = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]
    colour = {c: cmap[i % len(cmap)] for i, c in enumerate(conds)}
    bowls = {b: _bowl(b) for b in dict.fromkeys(c[1] for c in conds)}
    n_rows, n_cols = len(groups), len(policies)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4.2 * n_cols + 2.4, 4.2 * n_rows), squeeze=False)
    for i, group in enumerate(groups):
        for j, policy in enumerate(policies):
            ax = axes[i][j]
            drawn: dict[tuple[str, str, str], int] = {}
            for r in sorted(records, key=lambda r: (r.bowl, r.food, r.episode)):
                key = (r.group, r.bowl, r.food)
                if r.group != group or r.policy != policy or not r.tip_path_mm:
                    continue
                if drawn.get(key, 0) >= MAX_PATHS:
                    continue
                drawn[key] = drawn.get(key, 0) + 1
                p = np.asarray(r.tip_path_mm)
                ax.plot(p[:, 0], p[:, 1], color=colour[key], lw=0.5, alpha=0.35)
                geo = bowls[r.bowl]
                rim_mm = math.inf if geo is None else 1e3 * geo.rim_height_m
                low = np.where(p[:, 2] < rim_mm, p[:, 1], math.nan)  # inside the bowl: solid
                label = f"{spec_label(r.food)} / {spec_label(r.bowl)}"
                ax.plot(p[:, 0], low, color=colour[key], lw=1.1, alpha=0.8, label=label)
            for bowl in dict.fromkeys(k[1] for k in drawn):
                geo = bowls[bowl]
                if geo is not None:
                    ring = _outline_mm(geo)
                    ax.plot(ring[:, 0], ring[:, 1], color="0.3", lw=0.8, ls="--")
            ax.set_aspect("equal")
            ax.set_xlim(-110, 110)
            ax.set_ylim(-110, 110)
            ax.grid(alpha=0.25)
            ax.set_title(f"{labels.get(policy, policy)}: {group}", fontsize=10)
            if i == n_rows - 1:
                ax.set_xlabel("x [mm] (bowl frame)")
            if j == 0:
                ax.set_ylabel("y [mm]")
            handles, names = ax.get_legend_handles_labels()
            unique = dict(zip(names, handles, strict=True))
            if unique:
                ax.legend(unique.values(), unique.keys(), fontsize=6, loc="lower left")
    sep = "\n" if n_cols == 1 else " "  # a one-policy figure is too narrow for the subtitle on one line
    fig.suptitle(f"{title}\nspoon-tip paths from above (measured joints);{sep}solid: below the rim, dashed: inner wall")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
