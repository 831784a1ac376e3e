"""imrl-eval without simulation: the config and its errors, the seeds, the aggregates and tables
from synthetic records, the episode store, and the CLI's usage errors, resume and Ctrl-C (with
the episode runner replaced by a fake)."""

from __future__ import annotations

import json
import shutil
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import imrl_ctrl.evaluation as ev
from imrl_ctrl.cli.eval import main
from imrl_ctrl.config import CONFIG_ROOT, ConfigError, load_yaml, parse_model
from imrl_ctrl.eval_report import (
    aggregate,
    group_stats,
    markdown_report,
    markdown_table,
    paired_comparisons,
    write_plot,
)
from imrl_ctrl.eval_store import EPISODES_FILE, EpisodeLog, EpisodeRecord, StoreError, read_records, reusable
from imrl_ctrl.evaluation import Condition, EvalConfig, conditions, episode_seed, plan
from imrl_ctrl.sim.metrics import ScoopResult, summarize

DEFAULT = load_yaml(CONFIG_ROOT / "eval" / "default.yaml")


def _cfg(**changes: Any) -> EvalConfig:
    return parse_model(EvalConfig, {**DEFAULT, **changes}, "test")


def _err(**changes: Any) -> str:
    with pytest.raises(ConfigError) as info:
        _cfg(**changes)
    return str(info.value)


# --- config ------------------------------------------------------------------------------------------


def test_the_default_matrix() -> None:
    cfg = _cfg()
    conds = conditions(cfg)
    assert [c.group for c in conds].count("seen") == 3 and [c.group for c in conds].count("unseen") == 9
    assert conds[-1] == Condition("afs", "white_circular", "cereal", 1, 10)
    assert len(plan(cfg)) == 2 * (3 * 20 + 9 * 20 + 1)
    assert cfg.policies == ["bundled", "expert"] and cfg.workers == 2


def test_unknown_keys_are_named_with_the_valid_ones() -> None:
    err = _err(sen={"bowls": ["white_circular"], "foods": ["cereal"], "episodes": 1})
    assert "'sen'" in err and "seen" in err and "valid keys" in err
    err = _err(seen={"bowl": ["white_circular"], "foods": ["cereal"], "episodes": 1})
    assert "'seen.bowl'" in err and "bowls" in err


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"seen": {"bowls": ["white_circular"], "foods": ["cereal"], "episodes": 0}}, "seen.episodes"),
        ({"unseen": {"bowls": [], "foods": ["rice"], "episodes": 1}}, "unseen.bowls"),
        ({"afs": {"scoops": 0}}, "afs.scoops"),
        ({"policies": ["expert", "expert"]}, "policies"),
        ({"policies": []}, "policies"),
        ({"fill_fraction": 1.2}, "fill_fraction"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_values_name_the_field(changes: dict[str, Any], field: str) -> None:
    assert field in _err(**changes)


def test_a_condition_cannot_be_seen_and_unseen() -> None:
    err = _err(unseen={"bowls": ["white_circular"], "foods": ["cereal", "rice"], "episodes": 1})
    assert "both seen and unseen" in err and "white_circular x cereal" in err


def test_an_empty_matrix_is_refused() -> None:
    assert "nothing to evaluate" in _err(seen=None, unseen=None, afs=None)


def test_ablations_are_later_policies_and_the_flag_adds_them_last() -> None:
    assert _cfg(policies=["bundled", "expert", "runs/a"], ablations=["runs/a"]).ablations == ["runs/a"]
    for bad in (["runs/b"], ["bundled"]):  # not a policy; the reference itself
        err = _err(policies=["bundled", "expert", "runs/a"], ablations=bad)
        assert "ablations" in err and "--ablation" in err
    from imrl_ctrl.cli.eval import build_parser, resolve

    cfg = resolve(build_parser().parse_args(["--policy", "bundled", "runs/a", "expert", "--ablation", "runs/a"]))
    assert cfg.policies == ["bundled", "expert", "runs/a"] and cfg.ablations == ["runs/a"]
    cfg = resolve(build_parser().parse_args(["--ablation", "runs/b"]))  # beside the config's policies
    assert cfg.policies == ["bundled", "expert", "runs/b"] and cfg.ablations == ["runs/b"]


# --- seeds -------------------------------------------------------------------------------------------


def test_the_seed_formula() -> None:
    slot = zlib.crc32(b"white_circular|cereal") % 100_000
    assert episode_seed(3, "white_circular", "cereal", 7) == 3 * 1_000_000_000 + slot * 10_000 + 7
    afs_slot = zlib.crc32(b"afs|white_circular|cereal") % 100_000
    assert episode_seed(0, "white_circular", "cereal", 0, afs=True) == afs_slot * 10_000
    with pytest.raises(ValueError, match="episode index"):
        episode_seed(0, "white_circular", "cereal", 10_000)


def test_seeds_are_paired_distinct_and_independent_of_the_other_conditions() -> None:
    full = plan(_cfg())
    by_policy: dict[str, list[tuple[str, int, int]]] = {}
    for t in full:
        by_policy.setdefault(t.policy, []).append((t.condition.key, t.index, t.seed))
    assert by_policy["bundled"] == by_policy["expert"]  # every policy on the same seeds
    seeds = [s for _, _, s in by_policy["expert"]]
    assert len(set(seeds)) == len(seeds)
    only_unseen = plan(_cfg(seen=None, afs=None, policies=["expert"]))
    full_seeds = {(t.condition.key, t.index): t.seed for t in full}
    assert only_unseen and all(full_seeds[(t.condition.key, t.index)] == t.seed for t in only_unseen)
    fewer = plan(_cfg(seen={"bowls": ["white_circular"], "foods": ["jello"], "episodes": 2}, policies=["expert"]))
    assert all(full_seeds[(t.condition.key, t.index)] == t.seed for t in fewer)


# --- aggregates and tables from synthetic records -------------------------------------------------------


def _scoop(i: int, outcome: str = "success", frac: float = 0.02, phase: str = "hold") -> ScoopResult:
    return ScoopResult(
        index=i,
        scooped_count=int(frac * 500),
        scooped_fraction=frac,
        spilled_count=int(outcome == "spilled"),
        spill=outcome == "spilled",
        enough=outcome != "too_little",
        completed=outcome != "incomplete",
        max_spoon_bowl_force_n=20.0 if outcome == "collision_spoon" else 1.0,
        arm_contact=False,
        collision=outcome == "collision_spoon",
        success=outcome == "success",
        outcome=outcome,
        duration_s=5.0,
        policy_phase=phase,
    )


def _record(c: Condition, policy: str, i: int, scoops: list[ScoopResult], **kw: Any) -> EpisodeRecord:
    base: dict[str, Any] = {
        "config_id": "cfg",
        "scene_id": "scene",
        "group": c.group,
        "bowl": c.bowl,
        "food": c.food,
        "policy": policy,
        "policy_desc": f"{policy} (test)",
        "episode": i,
        "seed": episode_seed(0, c.bowl, c.food, i, afs=c.group == "afs"),
        "planned_scoops": c.scoops,
        "scoops": tuple(scoops),
        "metrics": summarize(scoops) if scoops else None,
        "executor_state": "STOPPED",
        "fault": None,
        "interventions": {},
        "watchdog": {},
        "act_ms_p50": 1.0,
        "act_ms_p99": 2.0,
        "wall_seconds": 3.0,
        "sim_seconds": 6.0,
    }
    return EpisodeRecord(**{**base, **kw})


SEEN = Condition("seen", "white_circular", "cereal", 4, 1)
AFS = Condition("afs", "white_circular", "cereal", 2, 3)


def _synthetic() -> list[EpisodeRecord]:
    outs = ["success", "spilled", "success", "too_little"]
    recs = [_record(SEEN, "expert", i, [_scoop(0, o, 0.01 * (i + 1))]) for i, o in enumerate(outs)]
    recs.append(_record(SEEN, "bc", 0, [], fault="refused to start", act_ms_p50=None))  # no scoop ran
    recs.append(_record(SEEN, "bc", 1, [_scoop(0, "collision_spoon", phase="fallback")],
                        interventions={"tilt": 3, "brake": 1}))  # fmt: skip
    recs.append(_record(AFS, "expert", 0, [_scoop(0, frac=0.04), _scoop(1, frac=0.03, phase="fallback"),
                                           _scoop(2, frac=0.02, phase="fallback")]))  # fmt: skip
    recs.append(_record(AFS, "expert", 1, [_scoop(0, frac=0.05), _scoop(1, "incomplete", frac=0.0)]))  # stopped early
    recs.append(_record(AFS, "expert", 5, [_scoop(0)]))  # outside the matrix (run 5 of 2): ignored
    return recs


def test_aggregates_count_unrun_scoops_as_failures() -> None:
    cells = aggregate([SEEN, AFS], ["expert", "bc"], _synthetic())
    cell = {(c.group, c.policy): c for c in cells}
    e = cell[("seen", "expert")]
    assert (e.episodes, e.scoops, e.planned_scoops) == (4, 4, 4)
    assert e.sur == pytest.approx(0.5) and e.sfr == pytest.approx(0.5) and e.collision_rate == 0.0
    assert e.afs_per_scoop == pytest.approx((0.01 + 0.02 + 0.03 + 0.04) / 4) and e.afs_total is None
    b = cell[("seen", "bc")]
    assert (b.episodes, b.scoops, b.faults, b.interventions) == (2, 1, 1, 4)
    assert b.sur == 0.0 and b.sfr == pytest.approx(0.5) and b.collision_rate == pytest.approx(0.5)
    assert b.act_ms_p50 == 1.0  # the median over the episodes that acted
    a = cell[("afs", "expert")]
    assert (a.episodes, a.scoops, a.planned_scoops) == (2, 5, 6)
    assert a.sur == pytest.approx(4 / 6) and a.sfr == pytest.approx(2 / 6)
    assert a.afs_total == pytest.approx((0.09 + 0.05) / 2) and a.afs == a.afs_total
    assert (a.fallbacks, a.fallback_successes, e.fallbacks, b.fallbacks, b.fallback_successes) == (2, 2, 0, 1, 0)
    empty = cell[("afs", "bc")]
    assert empty.episodes == 0 and empty.sur is None and empty.afs is None
    groups = {(g.group, g.policy): g for g in group_stats(cells)}
    assert groups[("afs", "bc")].conditions == 0 and groups[("afs", "bc")].sur is None
    assert groups[("seen", "expert")].sur == pytest.approx(0.5)
    assert 0.0 <= min(c.sur for c in cells if c.sur is not None) <= max(c.sur for c in cells if c.sur is not None) <= 1


def test_markdown_tables() -> None:
    cells = aggregate([SEEN, AFS], ["expert", "bc"], _synthetic())
    table = markdown_table(cells, group_stats(cells), ["expert", "bc"])
    lines = table.splitlines()
    assert lines[0].startswith("| group | bowl | food | episodes | expert SUR | expert SFR | expert AFS | bc SUR")
    assert len(lines) == 2 + 2 + 2  # head, rule, one condition + mean per group
    seen_row = lines[2].split(" | ")
    assert seen_row[4:7] == ["50% [15, 85]", "50% [15, 85]", "2.50%"] and seen_row[3] == "4/2"  # Wilson 2 of 4
    assert "**seen mean**" in lines[3] and "**AFS mean**" in lines[5]
    assert lines[3].split(" | ")[3] == "4/2"  # each policy's episodes, not their sum (a joined report's "240")
    assert "2/0 x 3 scoops" in lines[4] and "7.00%" in lines[4] and lines[4].endswith("| - | - | - |")
    report = markdown_report(cells, group_stats(cells), [("expert", "the expert"), ("bc", "a BC policy")], "hdr")
    assert table in report and "## Details" in report and "a BC policy" in report and "refused" not in report
    assert "Paired" not in report  # no comparison given
    assert "fallback scoops (won)" in report and report.count("| 2 (2) |") == 1 and report.count("| 1 (0) |") == 1


def test_a_condition_given_as_a_yaml_path_is_named_by_its_file_in_the_tables() -> None:
    probe = Condition("unseen", "configs/probe/bowls/black_circular.yaml", "configs/probe/foods/lentils.yaml", 1, 1)
    recs = [_record(probe, "expert", 0, [_scoop(0)])]
    cells = aggregate([probe], ["expert"], recs)
    row = markdown_table(cells, group_stats(cells), ["expert"]).splitlines()[2].split(" | ")
    assert row[1:3] == ["black_circular", "lentils"]
    details = markdown_report(cells, group_stats(cells), [("expert", "the expert")], "hdr")
    assert "| black_circular | lentils | expert |" in details and "configs/probe" not in details


def test_paired_comparisons_pair_scoops_by_seed_and_count_unrun_ones_as_failures() -> None:
    recs = _synthetic()
    cmps = paired_comparisons([SEEN, AFS], ["expert", "bc"], recs)
    assert [g for g, _ in cmps] == ["seen"]  # bc has no AFS runs: nothing to pair there
    c = cmps[0][1]
    # bc ran episodes 0 (no scoop: a failure) and 1 (a collision); expert succeeded on 0, spilled on 1
    assert (c.a, c.b, c.pairs, c.both, c.only_a, c.only_b, c.neither) == ("expert", "bc", 2, 0, 1, 0, 1)
    assert c.difference == pytest.approx(0.5) and c.p_value == 1.0
    recs.append(_record(SEEN, "bc", 2, [_scoop(0)]))  # a success where the expert succeeded too
    c = paired_comparisons([SEEN], ["expert", "bc"], recs)[0][1]
    assert (c.pairs, c.both, c.only_a) == (3, 1, 1)
    cells = aggregate([SEEN], ["expert", "bc"], recs)
    report = markdown_report(cells, group_stats(cells), [("expert", "e"), ("bc", "b")], "hdr", [("seen", c)])
    assert "## Paired on shared seeds" in report
    assert "| seen | expert | bc | 3 | 67% | 33% | +33 pts | 1 | 0 |" in report
    # the amounts of the same 3 scoops (bc's unrun scoop carried nothing), in the same row
    scooped = {(r.policy, r.episode): (r.scoops[0].scooped_fraction if r.scoops else 0.0) for r in recs
               if r.group == "seen"}
    amt = c.amounts
    assert amt is not None and amt.pairs == 3
    assert amt.mean_b == pytest.approx(sum(scooped["bc", i] for i in range(3)) / 3)
    assert amt.difference == pytest.approx(sum(scooped["expert", i] - scooped["bc", i] for i in range(3)) / 3)
    assert f"| {100 * amt.mean_a:.2f}% | {100 * amt.mean_b:.2f}% | {100 * amt.difference:+.2f} pts [" in report
    assert "Wilcoxon's signed-rank test" in report


def test_a_cells_afs_has_a_t_interval_over_its_scoops_or_its_runs_totals() -> None:
    from imrl_ctrl.stats import mean_interval

    recs = [_record(SEEN, "bc", i, [_scoop(0, frac=f)]) for i, f in enumerate([0.01, 0.02, 0.04])]
    recs.append(_record(SEEN, "bc", 3, []))  # an unrun scoop carried nothing
    (cell,) = aggregate([SEEN], ["bc"], recs)
    iv = mean_interval([0.01, 0.02, 0.04, 0.0])
    assert iv is not None and cell.afs_per_scoop == pytest.approx(iv[0])
    assert cell.afs_ci == pytest.approx((max(0.0, iv[1]), iv[2])) and cell.afs_ci[0] >= 0.0  # clipped at 0
    one_run = [_record(AFS, "bc", 0, [_scoop(k, frac=0.01) for k in range(AFS.scoops)])]
    assert aggregate([AFS], ["bc"], one_run)[0].afs_ci is None  # one run's total: no interval
    two = [*one_run, _record(AFS, "bc", 1, [_scoop(k, frac=0.02) for k in range(AFS.scoops)])]
    lo, hi = aggregate([AFS], ["bc"], two)[0].afs_ci or (0.0, 0.0)
    assert lo < AFS.scoops * 0.015 < hi


def test_the_plots_amount_whiskers_are_over_the_scoops_its_bars_show() -> None:
    from imrl_ctrl.eval_report import _whisker

    recs = [_record(SEEN, "bc", i, [_scoop(0, "success" if i else "spilled", frac=0.01 * (i + 1))]) for i in range(4)]
    (cell,) = aggregate([SEEN], ["bc"], recs)
    assert _whisker(cell, "sur") == cell.sur_ci and _whisker(cell, "sfr") == cell.sfr_ci
    assert _whisker(cell, "afs_per_scoop") == cell.afs_ci is not None
    lo, hi = cell.afs_ci or (0.0, 0.0)
    assert lo < (cell.afs_per_scoop or 0.0) < hi
    two = [_record(AFS, "bc", r, [_scoop(k, frac=0.01 * (r + 1)) for k in range(AFS.scoops)]) for r in range(2)]
    (run,) = aggregate([AFS], ["bc"], two)
    assert run.afs_ci is not None and _whisker(run, "afs_per_scoop") is None  # its interval is of the totals


def test_success_at_amount_bars_counts_clean_scoops_carrying_enough(tmp_path: Path) -> None:
    from imrl_ctrl.amount_curves import FAILED, bar_comparisons, bar_rates, clean_amounts, curve, write_amount_plot
    from imrl_ctrl.amount_curves import markdown_table as amount_table
    from imrl_ctrl.stats import wilson_interval

    recs = [_record(SEEN, "a", i, [_scoop(0, o, f)]) for i, (o, f) in
            enumerate([("success", 0.03), ("too_little", 0.004), ("spilled", 0.05), ("success", 0.012)])]  # fmt: skip
    recs += [_record(SEEN, "b", 0, [_scoop(0, "collision_spoon", 0.04)]), _record(SEEN, "b", 1, [])]
    recs += [_record(SEEN, "b", i, [_scoop(0, "success", 0.006)]) for i in (2, 3)]
    amounts = clean_amounts(recs)
    # a spill, a collision and an unrun scoop never count; a clean scoop with too little counts at low bars
    assert sorted(amounts[("seen", "a")].values()) == [FAILED, 0.004, 0.012, 0.03]
    assert sorted(amounts[("seen", "b")].values()) == [FAILED, FAILED, 0.006, 0.006]
    rates = {(r.policy, r.bar): r for r in bar_rates(amounts, ["seen"], ["a", "b"], [0.005, 0.01])}
    assert (rates[("a", 0.005)].successes, rates[("a", 0.01)].successes) == (2, 2)
    assert (rates[("b", 0.005)].successes, rates[("b", 0.01)].successes) == (2, 0)
    assert rates[("b", 0.01)].ci == wilson_interval(0, 4) and rates[("a", 0.005)].rate == 0.5
    cmp = {c.bar: c for c in bar_comparisons(amounts, ["seen"], ["a", "b"], [0.005, 0.01])}
    assert (cmp[0.005].only_a, cmp[0.005].only_b, cmp[0.005].difference) == (1, 1, 0.0)  # episode 0 against 2
    assert (cmp[0.01].only_a, cmp[0.01].only_b, cmp[0.01].pairs) == (2, 0, 4)
    xs = np.array([0.0, 0.004, 0.0041, 0.03, 0.031])
    assert curve(list(amounts[("seen", "a")].values()), xs).tolist() == [0.75, 0.75, 0.5, 0.25, 0.0]
    table = amount_table(list(rates.values()), list(cmp.values()), ["a", "b"], {"a": "a", "b": "b"})
    assert "| seen | 1% | 50% [15, 85] | 0% [0, 49] | +50 pts (0.5) |" in table
    path = write_amount_plot(amounts, ["seen", "unseen"], ["a", "b"], {"a": "a", "b": "b"}, [0.01], tmp_path / "a.png",
                             "test")  # fmt: skip
    assert path is not None and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert write_amount_plot({}, ["seen"], ["a"], {"a": "a"}, [0.01], tmp_path / "b.png", "test") is None


def test_amount_bars_are_percentages_of_the_bowl() -> None:
    assert _cfg(amount_bars_pct=[2.0, 0.5]).amount_bars_pct == [0.5, 2.0]
    assert "amount_bars_pct" in _err(amount_bars_pct=[0.0]) and "(0, 100]" in _err(amount_bars_pct=[150])
    assert "repeat" in _err(amount_bars_pct=[1.0, 1.0])


def test_the_plot_of_thirteen_conditions(tmp_path: Path) -> None:
    conds = conditions(_cfg())
    recs = [
        _record(
            c, p, i, [_scoop(k, "success" if (i + k + j) % 3 else "spilled", 0.01 * (1 + j)) for k in range(c.scoops)]
        )
        for c in conds
        for j, p in enumerate(["bundled", "expert"])
        for i in range(2)
    ]
    cells = aggregate(conds, ["bundled", "expert"], recs)
    path = write_plot(cells, ["bundled", "expert"], tmp_path / "eval.png", "imrl-eval test")
    assert path.stat().st_size > 10_000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_policy_labels_tell_a_sweeps_runs_apart_by_their_variant() -> None:
    from imrl_ctrl.eval_report import policy_labels

    assert policy_labels(["bundled", "runs/a/bc/policy"]) == {"bundled": "bundled", "runs/a/bc/policy": "a"}
    assert list(policy_labels(["expert", "runs/fig4/vis/seed-0/policy"]).values()) == ["expert", "vis"]
    f = "runs/fig4"
    runs = [f"{f}/imrl/seed-0/bc/policy", f"{f}/vis/seed-0/policy", "expert"]
    assert list(policy_labels(runs).values()) == ["imrl", "vis", "expert"]
    seeds = [f"{f}/imrl/seed-0/bc/policy", f"{f}/imrl/seed-1/bc/policy"]
    assert list(policy_labels(seeds).values()) == ["imrl/seed-0", "imrl/seed-1"]
    assert list(policy_labels(["a/x/policy", "b/x/policy"]).values()) == ["a", "b"]
    assert len(set(policy_labels(["x/policy", "x/bc/policy", "policy"]).values())) == 3  # never two alike


def test_fig4_pools_each_panel_over_its_cells_and_draws_every_panel(tmp_path: Path) -> None:
    from imrl_ctrl.fig4_plot import Pooled, pool, write_fig4
    from imrl_ctrl.stats import wilson_interval

    conds = conditions(_cfg())
    pols = ["bundled", "vis", "no_temporal"]
    # bundled succeeds on every scoop; vis on episode 0 only; the ablation on unseen rice only
    wins = {
        "bundled": lambda c, i: True,
        "vis": lambda c, i: i == 0,
        "no_temporal": lambda c, i: c.food == "rice",
    }
    recs = [
        _record(c, p, i, [_scoop(k, "success" if wins[p](c, i) else "too_little", 0.01) for k in range(c.scoops)])
        for c in conds
        for p in pols
        for i in range(min(c.episodes, 3))
    ]
    cells = aggregate(conds, pols, recs)
    unseen_vis = [c for c in cells if c.group == "unseen" and c.policy == "vis"]
    pooled = pool(unseen_vis)
    # the finished episodes' scoops (as the tables count them): 9 conditions x 3, episode 0 won
    assert pooled.scoops == 27 and pooled.rate == pytest.approx(9 / 27)
    assert pooled.ci == pytest.approx(wilson_interval(9, 27))
    rice = pool([c for c in cells if c.group == "unseen" and c.policy == "no_temporal"])
    assert rice.rate == pytest.approx(9 / 27)  # 3 bowls x 3 rice episodes
    assert pool([c for c in cells if c.policy == "nobody"]) == Pooled(None, None, 0)
    for ablations in (["no_temporal"], []):
        path = write_fig4(cells, pols, ablations, {p: p for p in pols}, tmp_path / "fig4.png", "test")
        assert path.stat().st_size > 10_000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fig4_draws_only_the_panels_its_groups_have_data_for(tmp_path: Path) -> None:
    from PIL import Image

    from imrl_ctrl.fig4_plot import fig4_panels, write_fig4

    conds = conditions(_cfg())
    pols = ["bundled", "vis", "no_temporal"]
    recs = [_record(c, p, 0, [_scoop(k, "success", 0.01) for k in range(c.scoops)]) for c in conds for p in pols]
    cells = aggregate(conds, pols, recs)
    unseen = [c for c in cells if c.group == "unseen"]
    afs = [c for c in cells if c.group == "afs"]
    assert fig4_panels(cells, ["no_temporal"]) == ["a", "b", "c", "d", "e"]
    assert fig4_panels(cells, []) == ["a", "b", "c", "d"]
    assert fig4_panels(unseen, []) == ["d"]  # imrl-eval --only unseen: the generalization panel alone
    assert fig4_panels(unseen, ["no_temporal"]) == ["d", "e"]
    assert fig4_panels(afs, ["nobody"]) == ["c"]
    assert fig4_panels([], ["no_temporal"]) == []
    sizes = {}
    for name, sub in (("all", cells), ("unseen", unseen), ("afs", afs), ("none", [])):
        path = write_fig4(sub, pols, ["no_temporal"], {p: p for p in pols}, tmp_path / f"{name}.png", name)
        with Image.open(path) as im:
            sizes[name] = im.size
    assert sizes["unseen"][1] < sizes["all"][1]  # one row of panels, not two
    assert sizes["afs"][0] < sizes["all"][0]


# --- the episode store ---------------------------------------------------------------------------------


def test_records_round_trip_and_a_torn_line_is_dropped(tmp_path: Path) -> None:
    recs = _synthetic()[:3]
    path = tmp_path / EPISODES_FILE
    with EpisodeLog(path) as log:
        for r in recs:
            log.append(r)
    assert read_records(path) == (recs, False)
    with path.open("a") as f:
        f.write('{"condition": "seen/whi')  # an interrupted write
    assert read_records(path) == (recs, True)
    assert path.read_text().endswith("\n") and read_records(path) == (recs, False)
    path.write_text(path.read_text() + '{"not": "a record"}\n')
    with pytest.raises(StoreError, match="line 4"):
        read_records(path)


def test_reusable_refuses_other_configs() -> None:
    recs = _synthetic()
    wanted = {r.key: ("scene", r.policy_desc) for r in recs if r.episode < 5}
    reused, outside = reusable(recs, wanted, "cfg", Path("x.jsonl"))
    assert len(reused) == len(recs) - 1 and outside == 1
    with pytest.raises(StoreError, match=r"different config.*--out"):
        reusable(recs, wanted, "other", Path("x.jsonl"))
    key = recs[0].key
    with pytest.raises(StoreError, match="policy 'expert' is now"):
        reusable(recs, {**wanted, key: ("scene", "retrained")}, "cfg", Path("x.jsonl"))
    with pytest.raises(StoreError, match="bowl 'white_circular' or food 'cereal'"):
        reusable(recs, {**wanted, key: ("other scene", recs[0].policy_desc)}, "cfg", Path("x.jsonl"))


# --- the command line ------------------------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str], *, fresh: bool = True) -> str:
    """Exit 2 with one line on stderr; with ``fresh``, no output folder was created."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("imrl-eval: error: ") and len(err.strip().splitlines()) == 1
    assert not Path("runs").exists()
    assert not (fresh and Path("out").exists())
    return err


def _config(tmp_path: Path, **changes: Any) -> str:
    p = tmp_path / "ev.yaml"
    p.write_text(json.dumps({**DEFAULT, **changes}))  # JSON is YAML
    return str(p)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--only", "seen", "fruit"], ["--only fruit", "seen, unseen, afs"]),
        (["--episodes", "0"], ["--episodes 0", "at least 1"]),
        (["--workers", "0"], ["--workers 0"]),
        (["--policy", "expert", "no/such/ckpt"], ["no/such/ckpt", "expert"]),
        (["--policy", "expert", "expert"], ["policies", "once"]),
        (["--config", "paper"], ["unknown eval 'paper'", "default"]),
    ],
)
def test_usage_errors(argv: list[str], words: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(argv, capsys)
    assert all(w in err for w in words), err


def test_bad_config_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    unseen = {"bowls": ["small_blue_circular", "soup_plate"], "foods": ["rice"], "episodes": 1}
    err = _fails(["--config", _config(tmp_path, unseen=unseen), "--policy", "expert"], capsys)
    assert "unseen.bowls" in err and "soup_plate" in err and "white_circular" in err
    err = _fails(["--config", _config(tmp_path, afs={"food": "pasta"}), "--policy", "expert"], capsys)
    assert "afs.food" in err and "pasta" in err
    err = _fails(["--config", _config(tmp_path, episodes=3)], capsys)
    assert "'episodes'" in err and "valid keys" in err
    err = _fails(["--config", _config(tmp_path, afs=None), "--only", "afs", "--policy", "expert"], capsys)
    assert "--only afs" in err


def _fake_runner(monkeypatch: pytest.MonkeyPatch, stop_after: int | None = None) -> list[ev.Job]:
    """Replace the simulation: a record per job whose outcome depends only on its seed."""
    calls: list[ev.Job] = []

    def fake(job: ev.Job) -> EpisodeRecord:
        if stop_after is not None and len(calls) == stop_after:
            raise KeyboardInterrupt
        calls.append(job)
        c, t = job.task.condition, job.task
        scoops = [
            _scoop(k, "success" if (t.seed + k) % 4 else "spilled", 0.001 * (t.seed % 7)) for k in range(c.scoops)
        ]
        return _record(c, t.policy, t.index, scoops, config_id=job.config_id, scene_id=job.scene_id,
                       policy_desc=job.policy_desc, seed=t.seed)  # fmt: skip

    monkeypatch.setattr(ev, "run_episode", fake)
    return calls


def test_resume_reruns_nothing_and_refuses_another_config(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    calls = _fake_runner(monkeypatch)
    argv = ["--smoke", "--policy", "expert", "--out", "out", "--workers", "1"]
    assert main(argv) == 0
    assert len(calls) == 3
    printed = capsys.readouterr().out
    assert "3 episodes (4 scoops) in total" in printed and "| **AFS mean** |" in printed
    summary = json.loads(Path("out/eval.json").read_text())
    assert summary["episodes"] == {"planned": 3, "finished": 3, "reused": 0, "run_now": 3} and summary["complete"]
    bars = summary["amount_bars"]
    assert bars["bars_pct"] == [0.5, 1.0, 2.0] and len(bars["rates"]) == 3 * 3  # 3 groups x 3 bars, one policy
    assert Path("out/amounts.png").is_file() and "## SUR at amount bars" in Path("out/eval.md").read_text()
    assert main(argv) == 0 and len(calls) == 3  # nothing rerun
    assert "reusing 3 finished episodes" in capsys.readouterr().out
    assert main([*argv, "--episodes", "2"]) == 0 and len(calls) == 5  # one more seen and unseen episode
    capsys.readouterr()
    err = _fails(["--config", _config(tmp_path, seed=1), *argv], capsys, fresh=False)
    assert "different config" in err and "--out" in err
    Path("plain").mkdir()
    (Path("plain") / "notes.txt").write_text("x")
    err = _fails(["--smoke", "--policy", "expert", "--out", "plain"], capsys, fresh=False)
    assert "not an imrl-eval folder" in err


def test_ctrl_c_keeps_what_finished_and_exits_130(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _fake_runner(monkeypatch, stop_after=2)
    argv = ["--smoke", "--policy", "expert", "--out", "out", "--workers", "1"]
    assert main(argv) == 130
    lines = Path("out", EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 2 == len(calls) and all(json.loads(line)["policy"] == "expert" for line in lines)
    summary = json.loads(Path("out/eval.json").read_text())
    assert summary["interrupted"] and summary["episodes"]["finished"] == 2
    assert Path("out/eval.md").exists() and Path("out/eval.png").exists()
    calls.clear()
    _fake_runner(monkeypatch)
    assert main(argv) == 0
    assert len(Path("out", EPISODES_FILE).read_text().splitlines()) == 3
    shutil.rmtree("out")


def test_no_stage_of_training_or_selection_sees_the_evals_unseen_conditions() -> None:
    """The zero-shot numbers are zero-shot only if the food images, the demos and the validation
    conditions (what design choices are selected on) hold none of the eval's unseen bowls and foods."""
    from imrl_ctrl.config import available, load_bowl, load_food, load_food_images, load_record

    unseen = parse_model(EvalConfig, load_yaml(CONFIG_ROOT / "eval" / "default.yaml"), "default").unseen
    assert unseen is not None
    held_out = set(unseen.bowls) | set(unseen.foods)
    images = load_food_images()
    assert images.bowls and images.foods, "an empty list means every shipped one, the unseen ones too"
    record = load_record()
    validation = parse_model(EvalConfig, load_yaml(CONFIG_ROOT / "eval" / "validation.yaml"), "validation")
    used = {*images.bowls, *images.foods, record.bowl, *record.foods}
    for group in (validation.seen, validation.unseen):
        assert group is not None
        used |= {*group.bowls, *group.foods}
    assert not used & held_out, f"trained or selected on {sorted(used & held_out)}"
    # the probe (configs/eval/probe.yaml) is zero-shot too: its files are none of those, nor shipped names
    probe = parse_model(EvalConfig, load_yaml(CONFIG_ROOT / "eval" / "probe.yaml"), "probe").unseen
    assert probe is not None and len(probe.bowls) >= 5 and len(probe.foods) >= 5
    names = {Path(s).stem for s in (*probe.bowls, *probe.foods)}
    assert not names & (used | held_out | set(available("bowls")) | set(available("foods")))
    for spec in probe.bowls:
        assert load_bowl(str(CONFIG_ROOT.parent / spec)).name == Path(spec).stem  # tables name a path by its file
    for spec in probe.foods:
        assert load_food(str(CONFIG_ROOT.parent / spec)).name == Path(spec).stem
