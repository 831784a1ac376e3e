"""The reports of ``imrl-eval``: the aggregates per condition x policy and per group, the Markdown
tables (eval.md), the bar chart (eval.png), the paper's Fig. 4 layout (fig4.png,
:mod:`imrl_ctrl.fig4_plot`), the success rate at every amount bar (amounts.png,
:mod:`imrl_ctrl.amount_curves`) and eval.json.

SUR, SFR and collision rate are shown in % of the scoops, each with its Wilson 95 % interval; AFS in
% of the bowl's volume: the mean per scoop for seen and unseen conditions, the total over the run's N
scoops for AFS runs. A scoop that an episode never ran (the executor stopped early) counts as a
failure. Policies share seeds, so the first policy is compared with each other one scoop for scoop
(McNemar's exact test on the scoops only one of them scooped, ``imrl_ctrl/stats.py``).
"""

from __future__ import annotations

import json
import math
import statistics
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from imrl_ctrl.amount_curves import bar_comparisons, bar_rates, clean_amounts, write_amount_plot
from imrl_ctrl.amount_curves import markdown_table as amount_table
from imrl_ctrl.config import spec_label
from imrl_ctrl.eval_store import EPISODES_FILE, GROUP_TITLES, EpisodeRecord, Group, planned_scoops
from imrl_ctrl.evaluation import SEED_FORMULA, Condition, Matrix
from imrl_ctrl.sim.metrics import FALLBACK_PHASE
from imrl_ctrl.stats import PairedAmounts, PairedComparison, mean_interval, paired, wilson_interval

NOTES = (
    "SUR: successful scoops / scoops. SFR: scoops that spilled, scooped too little or never ran / scoops. "
    "AFS: % of the bowl's volume scooped, the mean per scoop for seen and unseen conditions (one scoop "
    "from a fresh bowl per episode), the total over the N sequential scoops (no refill) for AFS runs "
    "(the paper's AFS). Group rows: means over the group's conditions. [lo, hi]: Wilson 95 % interval "
    "(a group's: of its scoops pooled)."
)

Interval = tuple[float, float]


# --- aggregates -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CellStats:
    """One condition x policy. Rates are over the planned scoops (unrun ones are failures); None
    when no episode finished. ``afs_per_scoop``: mean scooped fraction of the bowl's volume per
    scoop; ``afs_total``: (AFS runs only) mean over runs of the fraction scooped in the run's N scoops."""

    group: Group
    bowl: str
    food: str
    policy: str
    episodes: int
    scoops_per_episode: int
    scoops: int  # scoops that ran
    planned_scoops: int  # episodes x scoops per episode
    sur: float | None
    sfr: float | None
    collision_rate: float | None
    afs_per_scoop: float | None
    afs_total: float | None
    faults: int
    interventions: int  # safety-layer interventions, summed over the episodes
    act_ms_p50: float | None  # median over episodes of each episode's policy act() p50 [ms]
    wall_seconds: float
    successes: int = 0  # scoops that succeeded
    failures: int = 0  # scoops counted in SFR (unrun ones included)
    collisions: int = 0
    sur_ci: Interval | None = None  # Wilson 95 % intervals over the planned scoops
    sfr_ci: Interval | None = None
    collision_ci: Interval | None = None
    afs_ci: Interval | None = None  # t 95 % interval of the AFS shown: over the scoops, or the runs' totals
    fallbacks: int = 0  # scoops a learned policy ended on its fallback scoop (policy_phase "fallback")
    fallback_successes: int = 0  # of those, the successful ones

    @property
    def afs(self) -> float | None:
        """The AFS the tables show: the run total for AFS runs, else the mean per scoop."""
        return self.afs_total if self.group == "afs" else self.afs_per_scoop

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def cell_stats(c: Condition, policy: str, records: list[EpisodeRecord]) -> CellStats:
    """The aggregate of ``records`` (all of condition ``c`` and ``policy``)."""
    n = len(records)
    planned = n * c.scoops
    scoops = [s for r in records for s in r.scoops]

    def rate(count: float) -> float | None:
        return count / planned if planned else None

    missing = planned - len(scoops)
    successes = sum(s.success for s in scoops)
    failures = sum(s.spill or not s.enough or not s.completed for s in scoops) + missing
    collisions = sum(s.collision for s in scoops)
    fell_back = [s for s in scoops if s.policy_phase == FALLBACK_PHASE]

    def ci(count: int) -> Interval | None:
        return wilson_interval(count, planned) if planned else None

    run_total = sum(s.scooped_fraction for s in scoops)  # summed over the runs' scoops
    if c.group == "afs":  # the runs' totals (one run: no interval)
        afs_iv = mean_interval([sum(s.scooped_fraction for s in r.scoops) for r in records])
    else:  # every planned scoop, an unrun one carried nothing
        afs_iv = mean_interval([s.scooped_fraction for s in scoops] + [0.0] * missing)
    acts = [r.act_ms_p50 for r in records if r.act_ms_p50 is not None]
    return CellStats(
        group=c.group,
        bowl=c.bowl,
        food=c.food,
        policy=policy,
        episodes=n,
        scoops_per_episode=c.scoops,
        scoops=len(scoops),
        planned_scoops=planned,
        sur=rate(successes),
        sfr=rate(failures),
        collision_rate=rate(collisions),
        afs_per_scoop=rate(sum(s.scooped_fraction for s in scoops)),
        afs_total=run_total / n if n and c.group == "afs" else None,
        faults=sum(r.fault is not None for r in records),
        interventions=sum(sum(r.interventions.values()) for r in records),
        act_ms_p50=statistics.median(acts) if acts else None,
        wall_seconds=sum(r.wall_seconds for r in records),
        successes=successes,
        failures=failures,
        collisions=collisions,
        sur_ci=ci(successes),
        sfr_ci=ci(failures),
        collision_ci=ci(collisions),
        afs_ci=None if afs_iv is None else (max(0.0, afs_iv[1]), afs_iv[2]),
        fallbacks=len(fell_back),
        fallback_successes=sum(s.success for s in fell_back),
    )


def aggregate(conds: list[Condition], policies: list[str], records: Iterable[EpisodeRecord]) -> list[CellStats]:
    """Every condition x policy of the matrix (report order), from the records that belong to it."""
    by_cell: dict[tuple[str, str, str, int, str], list[EpisodeRecord]] = {}
    for r in records:
        by_cell.setdefault((r.group, r.bowl, r.food, r.planned_scoops, r.policy), []).append(r)
    cells = []
    for c in conds:
        for p in policies:
            recs = sorted(by_cell.get((c.group, c.bowl, c.food, c.scoops, p), []), key=lambda r: r.episode)
            cells.append(cell_stats(c, p, [r for r in recs if r.episode < c.episodes]))
    return cells


@dataclass(frozen=True)
class GroupStats:
    """One group x policy: means over its conditions that have a finished episode (each weighs the
    same); ``afs`` is the mean of the conditions' AFS as the tables show it."""

    group: Group
    policy: str
    conditions: int
    episodes: int
    sur: float | None
    sfr: float | None
    collision_rate: float | None
    afs: float | None
    faults: int
    interventions: int
    sur_ci: Interval | None = None  # Wilson 95 % intervals over the group's scoops pooled
    sfr_ci: Interval | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def group_stats(cells: list[CellStats]) -> list[GroupStats]:
    """Per group (seen, unseen, afs) and policy, in report order."""
    out = []
    keys = list(dict.fromkeys((c.group, c.policy) for c in cells))
    for group, policy in keys:
        mine = [c for c in cells if c.group == group and c.policy == policy]
        done = [c for c in mine if c.episodes]

        def mean(values: list[float | None]) -> float | None:
            vals = [v for v in values if v is not None]
            return sum(vals) / len(vals) if vals else None

        out.append(
            GroupStats(
                group=group,
                policy=policy,
                conditions=len(done),
                episodes=sum(c.episodes for c in mine),
                sur=mean([c.sur for c in done]),
                sfr=mean([c.sfr for c in done]),
                collision_rate=mean([c.collision_rate for c in done]),
                afs=mean([c.afs for c in done]),
                faults=sum(c.faults for c in mine),
                interventions=sum(c.interventions for c in mine),
                sur_ci=_pooled(done, "successes"),
                sfr_ci=_pooled(done, "failures"),
            )
        )
    return out


def _pooled(cells: list[CellStats], count: str) -> Interval | None:
    n = sum(c.planned_scoops for c in cells)
    return wilson_interval(sum(getattr(c, count) for c in cells), n) if n else None


def in_matrix(conds: list[Condition], records: Iterable[EpisodeRecord]) -> list[EpisodeRecord]:
    """The records of the matrix's episodes (a larger ``--episodes`` left more in the file)."""
    planned = {(c.group, c.bowl, c.food, c.scoops): c.episodes for c in conds}
    return [r for r in records if r.episode < planned.get((r.group, r.bowl, r.food, r.planned_scoops), 0)]


def paired_comparisons(
    conds: list[Condition], policies: Sequence[str], records: Iterable[EpisodeRecord]
) -> list[tuple[Group, PairedComparison]]:
    """Per group, the first policy against each other one, scoop for scoop: episode i of a condition
    has the same seed for every policy, so its scoop j is the same scene (an unrun scoop fails)."""
    outcomes: dict[tuple[str, str], dict[tuple[Any, ...], bool]] = {}
    amounts: dict[tuple[str, str], dict[tuple[Any, ...], float]] = {}
    for r in in_matrix(conds, records):
        mine = outcomes.setdefault((r.group, r.policy), {})
        carried = amounts.setdefault((r.group, r.policy), {})
        for key, s in planned_scoops(r):
            mine[key] = s is not None and s.success
            carried[key] = s.scooped_fraction if s is not None else 0.0
    out = []
    for group in dict.fromkeys(c.group for c in conds):
        ref = outcomes.get((group, policies[0]), {}) if policies else {}
        ref_amounts = amounts.get((group, policies[0]), {}) if policies else {}
        for other in policies[1:]:
            cmp = paired(policies[0], other, ref, outcomes.get((group, other), {}),
                         ref_amounts, amounts.get((group, other), {}))
            if cmp.pairs:
                out.append((group, cmp))
    return out


def _folder_name(spec: str) -> str:
    """A checkpoint path's name: its last folder but the trailing ``bc``, ``policy`` and ``seed-S``
    ones (``runs/fig4/vis/seed-0/policy`` -> ``vis``)."""
    parts = list(Path(spec).parts)
    while len(parts) > 1 and (parts[-1] in ("bc", "policy") or parts[-1].startswith("seed-")):
        parts.pop()
    return parts[-1] if parts else spec


def policy_labels(specs: Sequence[str]) -> dict[str, str]:
    """Short column names: a checkpoint path by its folder name (without trailing ``bc``, ``policy``
    and ``seed-S`` folders); where two would clash (a sweep's
    ``OUT/VARIANT/seed-S/bc/policy``), by the folders that tell the paths apart: without the leading
    ones every path shares (the variant's name kept before its seeds), the trailing ``bc``/``policy``
    folders and a last folder every path shares (one seed); the whole spec where even that clashes."""
    short = {s: _folder_name(s) for s in specs}
    if len(set(short.values())) == len(short):
        return short
    paths = {s: Path(s).parts for s in specs if len(Path(s).parts) > 1}
    lead = 0  # the leading folders every path shares
    if len(paths) > 1:
        for parts in zip(*paths.values(), strict=False):
            if len(set(parts)) > 1:
                break
            lead += 1
    if lead and all(len(p) > lead and p[lead].startswith("seed-") for p in paths.values()):
        lead -= 1  # the seeds of one variant: keep the variant's name
    trimmed = {}
    for s, parts in paths.items():
        rest = list(parts[lead:])
        while len(rest) > 1 and rest[-1] in ("bc", "policy"):
            rest.pop()
        trimmed[s] = rest
    lasts = {tuple(r[-1:]) for r in trimmed.values()}
    if len(lasts) == 1 and all(len(r) > 1 for r in trimmed.values()):
        trimmed = {s: r[:-1] for s, r in trimmed.items()}
    labels = {s: "/".join(trimmed[s]) if s in trimmed else s for s in specs}
    if len(set(labels.values())) < len(labels) or "" in labels.values():
        return {s: s for s in specs}
    return labels


def _pct(v: float | None, digits: int = 0) -> str:
    return "-" if v is None or math.isnan(v) else f"{100 * v:.{digits}f}%"


def _rate_ci(v: float | None, ci: Interval | None) -> str:
    """``45% [30, 61]``: a rate with its interval in %."""
    if v is None or ci is None:
        return _pct(v)
    return f"{_pct(v)} [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def paired_table(comparisons: list[tuple[Group, PairedComparison]], policies: Sequence[str]) -> str:
    """The first policy against each other one on the scoops they share."""
    labels = policy_labels(policies)
    head = ["group", "A", "B", "shared scoops", "A SUR", "B SUR", "A - B", "only A", "only B", "p (McNemar, exact)",
            "A amount", "B amount", "A - B amount [95 % CI]", "more A", "more B", "p (Wilcoxon)"]  # fmt: skip
    lines = [_row(head), _row(["---"] * 3 + ["---:"] * (len(head) - 3))]
    for group, c in comparisons:
        diff = c.difference
        lines.append(
            _row(
                [
                    GROUP_TITLES[group], labels[c.a], labels[c.b], str(c.pairs), _pct(c.sur_a), _pct(c.sur_b),
                    "-" if diff is None else f"{100 * diff:+.0f} pts", str(c.only_a), str(c.only_b),
                    f"{c.p_value:.3g}", *_amount_cells(c.amounts),
                ]
            )
        )  # fmt: skip
    return "\n".join(lines) + "\n\n" + AMOUNT_NOTE


#: under the paired table: what its amount columns are
AMOUNT_NOTE = (
    "Amount: the mean % of the bowl's volume a shared scoop carried (an unrun scoop: 0); A - B with its "
    "95 % t-interval over the shared scoops; more A / more B: the scoops where one carried more; "
    "p: Wilcoxon's signed-rank test (two-sided). Where both succeed on nearly every scoop, this is where "
    "they differ."
)


def _amount_cells(a: PairedAmounts | None) -> list[str]:
    if a is None:
        return ["-"] * 6
    ci = "" if a.difference_ci is None else f" [{100 * a.difference_ci[0]:+.2f}, {100 * a.difference_ci[1]:+.2f}]"
    return [f"{100 * a.mean_a:.2f}%", f"{100 * a.mean_b:.2f}%", f"{100 * a.difference:+.2f} pts{ci}",
            str(a.more_a), str(a.more_b), f"{a.p_value:.3g}"]  # fmt: skip


def _episodes(cells: list[CellStats]) -> str:
    counts = list(dict.fromkeys(c.episodes for c in cells))
    n = "/".join(str(k) for k in counts)
    if cells and cells[0].group == "afs":
        return f"{n} x {cells[0].scoops_per_episode} scoops"
    return n


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def markdown_table(cells: list[CellStats], groups: list[GroupStats], policies: Sequence[str]) -> str:
    """Rows: conditions grouped seen / unseen / AFS, each group followed by its mean; columns per
    policy: SUR, SFR, AFS."""
    labels = policy_labels(policies)
    head = ["group", "bowl", "food", "episodes"]
    for p in policies:
        head += [f"{labels[p]} SUR", f"{labels[p]} SFR", f"{labels[p]} AFS"]
    lines = [_row(head), _row(["---"] * 3 + ["---:"] * (len(head) - 3))]
    for group in ("seen", "unseen", "afs"):
        conds = list(dict.fromkeys((c.bowl, c.food) for c in cells if c.group == group))
        if not conds:
            continue
        for bowl, food in conds:
            row = [c for c in cells if (c.group, c.bowl, c.food) == (group, bowl, food)]
            by_policy = {c.policy: c for c in row}
            out = [GROUP_TITLES[group], spec_label(bowl), spec_label(food), _episodes(row)]
            for p in policies:
                c = by_policy[p]
                out += [_rate_ci(c.sur, c.sur_ci), _rate_ci(c.sfr, c.sfr_ci), _pct(c.afs, 2)]
            lines.append(_row(out))
        gs = {g.policy: g for g in groups if g.group == group}
        # each policy's episodes, as the condition rows give them (a joined report's policies share them)
        counts = "/".join(str(k) for k in dict.fromkeys(gs[p].episodes for p in policies if p in gs))
        out = [f"**{GROUP_TITLES[group]} mean**", "", "", counts]
        for p in policies:
            g = gs[p]
            out += [_rate_ci(g.sur, g.sur_ci), _rate_ci(g.sfr, g.sfr_ci), _pct(g.afs, 2)]
        lines.append(_row(out))
    return "\n".join(lines)


def details_table(cells: list[CellStats], policies: Sequence[str]) -> str:
    """Every condition x policy with every aggregate."""
    labels = policy_labels(policies)
    head = [
        "group",
        "bowl",
        "food",
        "policy",
        "episodes",
        "scoops",
        "SUR",
        "SFR",
        "collisions",
        "AFS per scoop",
        "AFS total",
        "faults",
        "interventions",
        "act p50 ms",
        "fallback scoops (won)",
    ]
    lines = [_row(head), _row(["---"] * 4 + ["---:"] * (len(head) - 4))]
    for c in cells:
        lines.append(
            _row(
                [
                    GROUP_TITLES[c.group],
                    spec_label(c.bowl),
                    spec_label(c.food),
                    labels[c.policy],
                    str(c.episodes),
                    f"{c.scoops}/{c.planned_scoops}",
                    _rate_ci(c.sur, c.sur_ci),
                    _rate_ci(c.sfr, c.sfr_ci),
                    _rate_ci(c.collision_rate, c.collision_ci),
                    _pct(c.afs_per_scoop, 2),
                    _pct(c.afs_total, 2),
                    str(c.faults),
                    str(c.interventions),
                    "-" if c.act_ms_p50 is None else f"{c.act_ms_p50:.2f}",
                    f"{c.fallbacks} ({c.fallback_successes})" if c.fallbacks else "-",
                ]
            )
        )
    return "\n".join(lines)


def markdown_report(
    cells: list[CellStats],
    groups: list[GroupStats],
    policies: Sequence[tuple[str, str]],
    header: str,
    comparisons: list[tuple[Group, PairedComparison]] | None = None,
    amount_bars: str = "",
) -> str:
    """eval.md: ``header``, the main table, its notes, the policies, the paired comparisons, the
    rates at the amount bars (``imrl_ctrl.amount_curves``) and the details table."""
    specs = [s for s, _ in policies]
    labels = policy_labels(specs)
    legend = "\n".join(f"- `{labels[s]}`: {d} (spec `{s}`)" for s, d in policies)
    pairs = f"## Paired on shared seeds\n\n{paired_table(comparisons, specs)}\n\n" if comparisons else ""
    bars = f"## SUR at amount bars\n\n{amount_bars}\n\n" if amount_bars else ""
    return (
        f"# imrl-eval\n\n{header}\n\n{markdown_table(cells, groups, specs)}\n\n{NOTES}\n\n"
        f"Policies:\n\n{legend}\n\n{pairs}{bars}## Details\n\n{details_table(cells, specs)}\n"
    )


def _whisker(c: CellStats, attr: str) -> Interval | None:
    """The interval eval.png draws on a cell's ``attr`` bar: Wilson's for SUR and SFR; for the AFS
    per scoop the t-interval over the scoops of a seen or unseen cell. An AFS run's cell has none:
    its ``afs_ci`` is over the runs' totals, not over the scoops its bar shows."""
    if attr == "afs_per_scoop":
        return c.afs_ci if c.group != "afs" else None
    ci: Interval | None = getattr(c, f"{attr}_ci")
    return ci


def write_plot(cells: list[CellStats], policies: Sequence[str], path: Path, title: str) -> Path:
    """Three panels (SUR, SFR, AFS), x = conditions grouped seen / unseen / AFS, one bar colour per
    policy, with 95 % whiskers (``_whisker``): Wilson's on SUR and SFR, a t-interval on the AFS per
    scoop of seen and unseen conditions. AFS bars are the mean per scoop everywhere (one scale); an
    AFS run's total is written over its bar.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    labels = policy_labels(policies)
    conds = list(dict.fromkeys((c.group, c.bowl, c.food) for c in cells))
    by = {(c.group, c.bowl, c.food, c.policy): c for c in cells}
    xs: list[float] = []
    x = 0.0
    for i, cond in enumerate(conds):
        if i and cond[0] != conds[i - 1][0]:
            x += 0.6  # a gap between groups
        xs.append(x)
        x += 1.0
    n_pol = len(policies)
    width = 0.8 / n_pol
    fig, axes = plt.subplots(3, 1, figsize=(max(8.0, 0.85 * len(conds) + 3.0), 9.5), sharex=True)
    panels = (
        ("sur", "SUR [% of scoops]"),
        ("sfr", "SFR [% of scoops]"),
        ("afs_per_scoop", "AFS per scoop [% of bowl]"),
    )
    colors = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]
    for ax, (attr, ylabel) in zip(axes, panels, strict=True):
        for j, p in enumerate(policies):
            vals = [getattr(by[(*cond, p)], attr) for cond in conds]
            ys = [math.nan if v is None else 100 * v for v in vals]
            pos = [xi + (j - (n_pol - 1) / 2) * width for xi in xs]
            ax.bar(pos, ys, width=width * 0.95, color=colors[j % len(colors)], label=labels[p])
            cis = [_whisker(by[(*cond, p)], attr) for cond in conds]
            known = [(x, y, ci) for x, y, ci in zip(pos, ys, cis, strict=True) if ci is not None and not math.isnan(y)]
            if known:  # a bar without an interval gets no whisker (not a zero-width one)
                ax.errorbar([k[0] for k in known], [k[1] for k in known],
                            yerr=[[y - 100 * ci[0] for _, y, ci in known], [100 * ci[1] - y for _, y, ci in known]],
                            fmt="none", ecolor="0.2", elinewidth=0.8, capsize=2)  # fmt: skip
            if attr == "afs_per_scoop":
                for xp, cond, y in zip(pos, conds, ys, strict=True):
                    total = by[(*cond, p)].afs_total
                    if cond[0] == "afs" and total is not None and not math.isnan(y):
                        ax.annotate(
                            f"total\n{100 * total:.1f}%", (xp, y), ha="center", va="bottom", fontsize=7,
                            xytext=(0, 2), textcoords="offset points",
                        )  # fmt: skip
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
        if attr != "afs_per_scoop":
            ax.set_ylim(0, 105)
        else:
            ax.set_ylim(0, ax.get_ylim()[1] * 1.25 + 1e-9)
        for i in range(1, len(conds)):
            if conds[i][0] != conds[i - 1][0]:
                ax.axvline((xs[i] + xs[i - 1]) / 2, color="0.6", lw=0.8, ls="--")
    for group in ("seen", "unseen", "afs"):
        idx = [i for i, c in enumerate(conds) if c[0] == group]
        if idx:
            mid = (xs[idx[0]] + xs[idx[-1]]) / 2
            axes[0].text(mid, 107, GROUP_TITLES[group], ha="center", va="bottom", fontsize=9, weight="bold")
    axes[-1].set_xticks(xs)
    ticks = [f"{food}\n{textwrap.fill(bowl.replace('_', ' '), 12)}" for _, bowl, food in conds]
    axes[-1].set_xticklabels(ticks, fontsize=8)
    axes[-1].set_xlabel("condition (food, bowl)")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, title="policy", loc="upper center", bbox_to_anchor=(0.5, 0.96), ncol=min(n_pol, 6))
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.91))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@dataclass(frozen=True)
class Written:
    """What write_outputs wrote: the printed table and the files."""

    table: str
    paths: list[Path]


def write_outputs(
    m: Matrix,
    records: Iterable[EpisodeRecord],
    out: Path,
    *,
    wall_seconds: float,
    reused: int,
    interrupted: bool,
) -> Written:
    """eval.json, eval.md and (when an episode finished) eval.png and fig4.png in ``out``, from the
    matrix's records."""
    recs = list(records)
    cells = aggregate(m.conditions, m.specs, recs)
    groups = group_stats(cells)
    comparisons = paired_comparisons(m.conditions, m.specs, recs)
    matrix_recs = in_matrix(m.conditions, recs)
    finished = sum(c.episodes for c in cells)
    amounts = clean_amounts(matrix_recs)
    bars = [b / 100.0 for b in m.cfg.amount_bars_pct]
    group_order: list[Group] = list(dict.fromkeys(c.group for c in m.conditions))
    bar_rates_ = bar_rates(amounts, group_order, m.specs, bars)
    bar_cmp = bar_comparisons(amounts, group_order, m.specs, bars)
    traj = finished > 0 and any(r.tip_path_mm and r.group in ("seen", "unseen") for r in matrix_recs)
    planned = len(m.jobs)
    labels = policy_labels(m.specs)
    header = (
        f"{finished} of {planned} episodes finished{' (interrupted)' if interrupted else ''}; seed {m.cfg.seed}, "
        f"fill {m.cfg.fill_fraction:.2f}, run config {m.cfg.run!r}, safety {m.cfg.safety!r}; "
        f"policies {', '.join(labels[s] for s in m.specs)}."
    )
    summary = {
        "config": m.cfg.model_dump(mode="json"),
        "config_id": m.config_id,
        "seed_formula": SEED_FORMULA,
        "policies": [{"spec": s, "label": labels[s], "description": d} for s, d in m.policies],
        "conditions": [
            {
                "group": c.group,
                "bowl": c.bowl,
                "food": c.food,
                "episodes": c.episodes,
                "scoops_per_episode": c.scoops,
                "seeds": [j.task.seed for j in m.jobs if j.task.condition == c and j.task.policy == m.specs[0]],
            }
            for c in m.conditions
        ],
        "cells": [c.as_dict() for c in cells],
        "groups": [g.as_dict() for g in groups],
        "paired": [{"group": g, **c.as_dict()} for g, c in comparisons],
        "amount_bars": {
            "bars_pct": m.cfg.amount_bars_pct,
            "rates": [r.as_dict() for r in bar_rates_],
            "paired": [c.as_dict() for c in bar_cmp],
        },
        "episodes": {"planned": planned, "finished": finished, "reused": reused, "run_now": finished - reused},
        "complete": finished == planned,
        "interrupted": interrupted,
        "wall_seconds": wall_seconds,
        "episode_wall_seconds": sum(c.wall_seconds for c in cells),
        "files": {
            "episodes": EPISODES_FILE,
            "markdown": "eval.md",
            "plot": "eval.png" if finished else None,
            "fig4": "fig4.png" if finished else None,
            "trajectories": "trajectories.png" if traj else None,
            "amounts": "amounts.png" if finished else None,
        },
    }
    paths = [out / "eval.json", out / "eval.md"]
    paths[0].write_text(json.dumps(summary, indent=2))
    bars_md = amount_table(bar_rates_, bar_cmp, m.specs, labels)
    paths[1].write_text(markdown_report(cells, groups, m.policies, header, comparisons, bars_md))
    if finished:
        title = f"imrl-eval: {finished} episodes, seed {m.cfg.seed}, fill {m.cfg.fill_fraction:.2f}"
        paths.append(write_plot(cells, m.specs, out / "eval.png", title))
        from imrl_ctrl.fig4_plot import write_fig4

        paths.append(write_fig4(cells, m.specs, m.cfg.ablations, labels, out / "fig4.png", title))
        drawn = write_amount_plot(amounts, group_order, m.specs, labels, bars, out / "amounts.png", title)
        paths += [drawn] if drawn is not None else []
        if traj:
            from imrl_ctrl.trajectories import write_trajectory_plot

            written = write_trajectory_plot(matrix_recs, m.specs, labels, out / "trajectories.png", title)
            paths += [written] if written is not None else []
    return Written(markdown_table(cells, groups, m.specs), paths)
