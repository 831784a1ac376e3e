"""fig4.png: the evaluation drawn as the paper's Fig. 4 draws its comparison.

The first policy is the reference (IMRL); the policies listed as ablations (``ablations`` in the eval
config, ``imrl-eval --ablation``) are drawn against it in the ablation panel, every other policy (the
baselines, the expert) against it in the others.

- (a)-(c) the seen bowls, per food: SUR and SFR with Wilson 95 % whiskers, and AFS, the mean per
  scoop of the seen conditions beside the AFS run's total (the paper's 10-scoop AFS), with t 95 %
  whiskers (over a condition's scoops; over the runs' totals, so none for a single run);
- (d) generalization: SUR on the unseen conditions per bowl (pooled over the foods), per food
  (pooled over the bowls) and over all of them;
- (e) ablations: SUR on seen, unseen and the AFS run's scoops, pooled, the reference against its
  ablations.

Only the panels the evaluation has data for are drawn, each as wide as in the full figure: an
``imrl-eval --only unseen`` draws (d) alone, and (e) needs ablations.

A pooled rate is the successes over the scoops of its cells' finished episodes (a scoop an episode
never ran is a failure, as in the tables), its interval Wilson's on that count: the cells share
nothing but the policy, so the scoops are independent.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imrl_ctrl.config import spec_label
from imrl_ctrl.eval_report import CellStats
from imrl_ctrl.stats import wilson_interval


@dataclass(frozen=True)
class Pooled:
    """A rate over several cells' planned scoops, with its Wilson 95 % interval (None: no scoop)."""

    rate: float | None
    ci: tuple[float, float] | None
    scoops: int


def pool(cells: Sequence[CellStats], count: str = "successes") -> Pooled:
    """``count`` (successes, failures) summed over ``cells`` against their planned scoops."""
    n = sum(c.planned_scoops for c in cells if c.episodes)
    if not n:
        return Pooled(None, None, 0)
    k = sum(getattr(c, count) for c in cells if c.episodes)
    return Pooled(k / n, wilson_interval(k, n), n)


@dataclass(frozen=True)
class _Series:
    label: str
    color: Any
    values: list[Pooled]


def _bars(ax: Any, ticks: Sequence[str], series: Sequence[_Series], ylabel: str, *, rates: bool = True) -> None:
    """Grouped bars, one group per tick and one bar per series, in %; whiskers where an interval is
    known (Wilson's for rates, on a 0-105 % axis; a t-interval for amounts)."""
    width = 0.8 / max(len(series), 1)
    for j, s in enumerate(series):
        pos = [i + (j - (len(series) - 1) / 2) * width for i in range(len(ticks))]
        ys = [math.nan if v.rate is None else 100 * v.rate for v in s.values]
        ax.bar(pos, ys, width=width * 0.95, color=s.color, label=s.label)
        known = [(x, y, v.ci) for x, y, v in zip(pos, ys, s.values, strict=True) if v.ci is not None]
        if known:  # a bar without an interval gets no whisker (not a zero-width one)
            ax.errorbar([k[0] for k in known], [k[1] for k in known],
                        yerr=[[y - 100 * ci[0] for _, y, ci in known], [100 * ci[1] - y for _, y, ci in known]],
                        fmt="none", ecolor="0.2", elinewidth=0.8, capsize=2)  # fmt: skip
    ax.set_xticks(range(len(ticks)))
    ax.set_xticklabels([textwrap.fill(t, 14) for t in ticks], fontsize=8)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    if rates:
        ax.set_ylim(0, 105)


def _note(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=9, color="0.4", wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


def fig4_panels(cells: Sequence[CellStats], ablations: Sequence[str]) -> list[str]:
    """The panels fig4.png draws for these cells, of "a"-"e": only those with data ((e) only with
    ablations among the cells' policies); an evaluation limited with ``--only`` draws fewer."""
    groups = {c.group for c in cells}
    policies = {c.policy for c in cells}
    has = {
        "a": "seen" in groups,
        "b": "seen" in groups,
        "c": bool(groups & {"seen", "afs"}),
        "d": "unseen" in groups,
        "e": bool(groups) and any(a in policies for a in ablations),
    }
    return [k for k, v in has.items() if v]


def write_fig4(
    cells: Sequence[CellStats],
    policies: Sequence[str],
    ablations: Sequence[str],
    labels: dict[str, str],
    path: Path,
    title: str,
) -> Path:
    """Write fig4.png (see the module docstring) from the eval's cells; ``policies`` in report order."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    colors = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]
    color = {p: colors[i % len(colors)] for i, p in enumerate(policies)}
    compared = [p for p in policies if p not in ablations]  # the reference, then the baselines
    ablated = [policies[0], *[p for p in policies if p in ablations]] if ablations else []

    def select(group: str, policy: str, *, bowl: str | None = None, food: str | None = None) -> list[CellStats]:
        return [
            c for c in cells
            if c.group == group and c.policy == policy and bowl in (None, c.bowl) and food in (None, c.food)
        ]  # fmt: skip

    def series(pols: Sequence[str], values: Callable[[str], list[Pooled]]) -> list[_Series]:
        return [_Series(labels[p], color[p], values(p)) for p in pols]

    seen_foods = list(dict.fromkeys(c.food for c in cells if c.group == "seen"))
    unseen_bowls = list(dict.fromkeys(c.bowl for c in cells if c.group == "unseen"))
    unseen_foods = list(dict.fromkeys(c.food for c in cells if c.group == "unseen"))
    afs_cells = [c for c in cells if c.group == "afs"]

    present = fig4_panels(cells, ablations)
    gen_bars = len(compared) * (len(unseen_bowls) + len(unseen_foods) + 1)
    rows = [r for r in (("a", "b", "c"), ("d", "e")) if any(k in present for k in r)]
    weight = {"a": 1.0, "b": 1.0, "c": 1.0, "d": 2.0, "e": 1.0}  # (d) is as wide as two
    # every panel as wide as in the full figure: the figure is as wide as its widest row, and a
    # shorter row is padded on the right
    span = max((sum(weight[k] for k in r if k in present) for r in rows), default=3.0)
    full = max(12.0, 0.3 * gen_bars + 6.0)  # the full figure's width (12 in without unseen bars)
    fig = plt.figure(figsize=(max(min(20.0, full * span / 3.0), 7.0), 1.0 + 4.25 * max(len(rows), 1)))
    axes: dict[str, Any] = {}
    outer = fig.add_gridspec(max(len(rows), 1), 1)
    for i, r in enumerate(rows):
        keys = [k for k in r if k in present]
        ratios = [weight[k] for k in keys]
        pad = span - sum(ratios)
        inner = outer[i].subgridspec(1, len(keys) + (pad > 0), width_ratios=ratios + ([pad] if pad > 0 else []))
        axes.update({k: fig.add_subplot(inner[0, j]) for j, k in enumerate(keys)})
    if not rows:
        _note(fig.add_subplot(outer[0]), "no conditions in this evaluation")

    if "a" in present:
        for ax, count, name in ((axes["a"], "successes", "SUR"), (axes["b"], "failures", "SFR")):

            def per_food(p: str, count: str = count) -> list[Pooled]:
                return [pool(select("seen", p, food=f), count) for f in seen_foods]

            _bars(ax, [spec_label(f) for f in seen_foods], series(compared, per_food), f"{name} [% of scoops]")
            ax.set_title(f"({'a' if name == 'SUR' else 'b'}) seen bowl: {name} per food", fontsize=10)

    def afs_values(p: str) -> list[Pooled]:
        out = []
        for f in seen_foods:  # one seen bowl: one cell, with its interval (several: their mean, none)
            mine = [c for c in select("seen", p, food=f) if c.afs_per_scoop is not None]
            mean = sum(c.afs_per_scoop or 0.0 for c in mine) / len(mine) if mine else None
            out.append(Pooled(mean, mine[0].afs_ci if len(mine) == 1 else None, 0))
        runs = [c for c in afs_cells if c.policy == p and c.afs_total is not None]
        total = sum(c.afs_total or 0.0 for c in runs) / len(runs) if runs else None
        return out + ([Pooled(total, runs[0].afs_ci if len(runs) == 1 else None, 0)] if afs_cells else [])

    afs_ticks = [f"{spec_label(f)} (per scoop)" for f in seen_foods]
    if afs_cells:
        afs_ticks.append(f"{spec_label(afs_cells[0].food)}: {afs_cells[0].scoops_per_episode} scoops (total)")
    if "c" in present:
        ax_afs = axes["c"]
        _bars(ax_afs, afs_ticks, series(compared, afs_values), "AFS [% of the bowl's volume]", rates=False)
        ax_afs.set_title("(c) amount of food scooped", fontsize=10)

    if "d" in present:
        ax_gen = axes["d"]
        gen_ticks = [*map(spec_label, unseen_bowls), *map(spec_label, unseen_foods), "all unseen"]

        def gen_values(p: str) -> list[Pooled]:
            per_bowl = [pool(select("unseen", p, bowl=b)) for b in unseen_bowls]
            per_food = [pool(select("unseen", p, food=f)) for f in unseen_foods]
            return [*per_bowl, *per_food, pool(select("unseen", p))]

        _bars(ax_gen, [t.replace("_", " ") for t in gen_ticks], series(compared, gen_values), "SUR [% of scoops]")
        for x in (len(unseen_bowls) - 0.5, len(unseen_bowls) + len(unseen_foods) - 0.5):
            ax_gen.axvline(x, color="0.6", lw=0.8, ls="--")
        ax_gen.set_title(
            "(d) generalization: unseen bowls (over their foods), unseen foods (over the bowls)", fontsize=10
        )

    if "e" in present:
        ax_abl = axes["e"]
        groups = [g for g in ("seen", "unseen", "afs") if any(c.group == g for c in cells)]
        _bars(
            ax_abl, [{"afs": "AFS run's scoops"}.get(g, g) for g in groups],
            series(ablated, lambda p: [pool(select(g, p)) for g in groups]), "SUR [% of scoops]",
        )  # fmt: skip
        ax_abl.set_title("(e) ablations", fontsize=10)
        ax_abl.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)

    handles = [plt.Rectangle((0, 0), 1, 1, color=color[p]) for p in compared]
    h = fig.get_figheight()  # the title and the legend take the top inch, whatever the rows
    fig.legend(handles, [labels[p] for p in compared], title="policy", loc="upper center",
               bbox_to_anchor=(0.5, 1.0 - 0.45 / h), ncol=min(len(compared), 6))  # fmt: skip
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.95 / h))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
