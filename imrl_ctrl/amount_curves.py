"""Success at every amount bar: ``imrl-eval``'s amounts.png and the "SUR at amount bars" table.

A scoop counts as a success (``imrl_ctrl/sim/metrics.py``) when it ran to the end, spilled nothing,
hit nothing and carried at least ``min_amount_particles`` pieces (the run config's bar; 2 by
default). Where every policy carries far more than that, the bar no longer tells them apart: success
saturates, and only the amount differs. So the report also shows, per group and policy, the share of
the planned scoops that were *clean* (ran to the end, no spill, no collision) and carried at least
``x`` % of the bowl's volume, for every ``x``: one curve, whose every point is a possible success
bar, and whose area is the mean amount of the clean scoops (a failed or unrun scoop carries 0).

The table gives the rates at the eval config's ``amount_bars_pct``, each with its Wilson 95 %
interval over the group's planned scoops, and the first policy against each other one scoop for
scoop at each bar (McNemar's exact test, as the paired table). These are the records' own amounts:
no episode is rerun, and the success bar the episodes were scored with is unchanged.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imrl_ctrl.eval_store import GROUP_TITLES, EpisodeRecord, Group, planned_scoops
from imrl_ctrl.stats import paired, wilson_interval

#: the curve's value where a scoop does not count at any bar (failed or never ran)
FAILED = -1.0


def clean_amounts(records: Iterable[EpisodeRecord]) -> dict[tuple[Group, str], dict[tuple[Any, ...], float]]:
    """Per (group, policy), each planned scoop (keyed by ``planned_scoops``, as the paired comparison
    keys it) -> the fraction of the bowl it carried if it was clean, else FAILED."""
    out: dict[tuple[Group, str], dict[tuple[Any, ...], float]] = {}
    for r in records:
        mine = out.setdefault((r.group, r.policy), {})
        for key, s in planned_scoops(r):
            clean = s is not None and s.completed and not s.spill and not s.collision
            mine[key] = s.scooped_fraction if clean and s is not None else FAILED
    return out


@dataclass(frozen=True)
class BarRate:
    """One group x policy x bar: the clean scoops carrying at least ``bar`` of the bowl, of ``scoops``."""

    group: Group
    policy: str
    bar: float  # fraction of the bowl's volume
    successes: int
    scoops: int
    rate: float
    ci: tuple[float, float]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class BarComparison:
    """The first policy against another at one bar, on the scoops both were planned."""

    group: Group
    a: str
    b: str
    bar: float
    pairs: int
    only_a: int
    only_b: int
    difference: float | None  # rate of a - rate of b on the shared scoops
    p_value: float

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def bar_rates(
    amounts: dict[tuple[Group, str], dict[tuple[Any, ...], float]],
    groups: Sequence[Group],
    policies: Sequence[str],
    bars: Sequence[float],
) -> list[BarRate]:
    """The rate at each bar (a fraction of the bowl) per group and policy that has scoops."""
    out = []
    for g in groups:
        for p in policies:
            vals = np.array(list(amounts.get((g, p), {}).values()), dtype=np.float64)
            if not vals.size:
                continue
            for bar in bars:
                k = int(np.count_nonzero(vals >= bar))
                out.append(BarRate(g, p, float(bar), k, int(vals.size), k / vals.size, wilson_interval(k, vals.size)))
    return out


def bar_comparisons(
    amounts: dict[tuple[Group, str], dict[tuple[Any, ...], float]],
    groups: Sequence[Group],
    policies: Sequence[str],
    bars: Sequence[float],
) -> list[BarComparison]:
    """Per group and bar, the first policy against each other one, scoop for scoop (McNemar)."""
    out = []
    for g in groups:
        ref = amounts.get((g, policies[0]), {}) if policies else {}
        for other in policies[1:]:
            mine = amounts.get((g, other), {})
            for bar in bars:
                c = paired(policies[0], other, {k: v >= bar for k, v in ref.items()},
                           {k: v >= bar for k, v in mine.items()})  # fmt: skip
                if c.pairs:
                    out.append(BarComparison(g, c.a, c.b, float(bar), c.pairs, c.only_a, c.only_b, c.difference,
                                             c.p_value))  # fmt: skip
    return out


def curve(values: Sequence[float], xs: np.ndarray) -> np.ndarray:
    """The share of ``values`` (clean amounts, FAILED for the rest) that are at least each of ``xs``."""
    v = np.sort(np.asarray(values, dtype=np.float64))
    if not v.size:
        return np.full(xs.shape, np.nan)
    return np.asarray(1.0 - np.searchsorted(v, xs, side="left") / v.size)


def markdown_table(
    rates: list[BarRate], comparisons: list[BarComparison], policies: Sequence[str], labels: dict[str, str]
) -> str:
    """Rows: group x bar; columns: each policy's rate with its interval, then the first policy's
    difference to each other one (McNemar's p in brackets)."""
    if not rates:
        return ""
    by = {(r.group, r.policy, r.bar): r for r in rates}
    cmp = {(c.group, c.b, c.bar): c for c in comparisons}
    ref = policies[0]
    head = ["group", "at least (% of the bowl)", *(labels[p] for p in policies)]
    head += [f"{labels[ref]} - {labels[p]} (p)" for p in policies[1:]]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---", "---:"] + ["---:"] * (len(head) - 2)) + " |"]
    keys = list(dict.fromkeys((r.group, r.bar) for r in rates))
    for g, bar in keys:
        row = [GROUP_TITLES[g], f"{100 * bar:g}%"]
        for p in policies:
            r = by.get((g, p, bar))
            row.append("-" if r is None else f"{100 * r.rate:.0f}% [{100 * r.ci[0]:.0f}, {100 * r.ci[1]:.0f}]")
        for p in policies[1:]:
            c = cmp.get((g, p, bar))
            row.append("-" if c is None or c.difference is None else f"{100 * c.difference:+.0f} pts ({c.p_value:.2g})")
        lines.append("| " + " | ".join(row) + " |")
    note = (
        "At least x: the planned scoops that ran to the end, spilled nothing, hit nothing and carried at least "
        "x % of the bowl's volume (an unrun scoop fails), with the Wilson 95 % interval; A - B: on the scoops "
        "both were planned, with McNemar's exact p. The episodes' own success bar (the run config's "
        "min_amount_particles) is unchanged; amounts.png draws these rates at every x."
    )
    return "\n".join(lines) + "\n\n" + note


def write_amount_plot(
    amounts: dict[tuple[Group, str], dict[tuple[Any, ...], float]],
    groups: Sequence[Group],
    policies: Sequence[str],
    labels: dict[str, str],
    bars: Sequence[float],
    path: Path,
    title: str,
) -> Path | None:
    """amounts.png: one panel per group with scoops, a step curve per policy of the clean scoops
    carrying at least x % of the bowl, the eval config's bars marked. None when no group has scoops."""
    shown = [g for g in groups if any(amounts.get((g, p)) for p in policies)]
    if not shown:
        return None
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    colors = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]
    fig, axes = plt.subplots(1, len(shown), figsize=(5.2 * len(shown), 4.8), squeeze=False)
    for ax, g in zip(axes[0], shown, strict=True):
        top = max((max(amounts.get((g, p), {}).values(), default=0.0) for p in policies), default=0.0)
        xs = np.linspace(0.0, max(top, max(bars, default=0.0)) * 1.05 + 1e-9, 400)
        counts = []
        for j, p in enumerate(policies):
            vals = list(amounts.get((g, p), {}).values())
            if vals:
                counts.append(len(vals))
                ax.step(100 * xs, 100 * curve(vals, xs), where="post", color=colors[j % len(colors)],
                        label=labels[p], lw=1.4)  # fmt: skip
        for bar in bars:
            ax.axvline(100 * bar, color="0.6", lw=0.8, ls=":")
        n = "/".join(str(k) for k in dict.fromkeys(counts))
        ax.set_title(f"{GROUP_TITLES[g]} ({n} scoops a policy)")
        ax.set_xlabel("success bar: at least x % of the bowl's volume a scoop")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
        ax.set_axisbelow(True)
    axes[0][0].set_ylabel("clean scoops carrying at least x [% of scoops]")
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, title="policy", loc="lower center", ncol=min(len(names), 6), fontsize=8)
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.12, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
