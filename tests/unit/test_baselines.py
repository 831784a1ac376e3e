"""The comparison's baselines: the Vis primitive (policies/primitive.py) step by step on a given
anchor, its checkpoint and its errors, and every row of configs/sweep/fig4.yaml being a config
imrl-train accepts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imrl_ctrl.cli.train import apply_overrides
from imrl_ctrl.config import CONFIG_ROOT, read_yaml
from imrl_ctrl.policy_factory import LearnedPolicy, PolicySpecError, make_policy
from imrl_ctrl.sweep import SweepConfig
from policies import primitive as prim_mod
from policies.bc import ANCHORED, target_from_action
from policies.checkpoint import CheckpointError
from policies.config import PolicyTrainConfig
from policies.primitive import Primitive, PrimitiveError, PrimitiveRuntime, is_primitive, resample
from policies.runtime import FLOOR_CLEARANCE_M
from policies.scene_anchor import ScoopAnchor


def test_every_row_of_the_fig4_comparison_is_a_config_imrl_train_accepts() -> None:
    """Each variant's overrides on its config validate (no_geometric once did not: an absolute
    action with the anchored-only options of the shipped config), and the baselines are there."""
    sweep = SweepConfig.model_validate(read_yaml(CONFIG_ROOT / "sweep" / "fig4.yaml")[1])
    names = [v.name for v in sweep.variants]
    assert {"imrl", "imagenet_frozen", "scone_like", "vis", "no_visual_physical", "no_temporal",
            "no_geometric"} <= set(names)
    for v in sweep.variants:
        base = read_yaml(CONFIG_ROOT / "policy" / f"{v.config}.yaml")[1]
        cfg = PolicyTrainConfig.model_validate(apply_overrides(base, {**sweep.set, **v.set}))
        if v.name == "scone_like":  # RGB only: no representation learning, no scoop point, no anchor
            assert cfg.representation.optim.epochs == 0 and not cfg.bc.model.scoop_point_input
            assert cfg.bc.model.action == "absolute"
    assert next(v for v in sweep.variants if v.name == "vis").stage == "vis"
    assert sweep.eval is not None and sweep.eval.ablations == ["no_visual_physical", "no_temporal", "no_geometric"]


def test_the_sweeps_ablations_go_to_imrl_eval_after_the_other_policies() -> None:
    """eval_argv: the reference and the baselines under --policy (the config's order, the expert
    after the runs), the ablations under --ablation; an ablation that is not a later variant is refused."""
    import argparse

    from imrl_ctrl.cli.sweep import eval_argv
    from imrl_ctrl.config import ConfigError, parse_model
    from imrl_ctrl.sweep import plan_runs

    data = read_yaml(CONFIG_ROOT / "sweep" / "fig4.yaml")[1]
    sweep = SweepConfig.model_validate(data)
    assert sweep.eval is not None
    args = argparse.Namespace(engine="local", ray_address=None, workers=2)
    argv = eval_argv(sweep.eval, plan_runs(sweep, Path("out")), Path("out"), args)
    pol, abl = argv.index("--policy"), argv.index("--ablation")
    named = [Path(a).parts[1] if "/" in a else a for a in argv[pol + 1 : argv.index("--out")]]
    assert named == ["imrl", "imagenet_frozen", "scone_like", "vis", "bundled", "expert"]
    assert [Path(a).parts[1] for a in argv[abl + 1 : argv.index("--engine")]] == [
        "no_visual_physical", "no_temporal", "no_geometric"]  # fmt: skip
    for stray in (["imrl"], ["no_such_variant"]):  # the reference itself, a typo
        with pytest.raises(ConfigError, match=r"eval\.ablations"):
            parse_model(SweepConfig, {**data, "eval": {**data["eval"], "ablations": stray}}, "test")


def test_a_sweep_narrowed_to_some_variants_keeps_their_folders_and_only_their_ablations() -> None:
    """select_variants (imrl-sweep --variants): the named variants in the config's order, in the same
    run folders as the whole sweep; only the selected ablations; a typo, or ablations without the
    reference, is a clear ConfigError."""
    from imrl_ctrl.config import ConfigError
    from imrl_ctrl.sweep import plan_runs, select_variants

    sweep = SweepConfig.model_validate(read_yaml(CONFIG_ROOT / "sweep" / "fig4.yaml")[1])
    whole = {r.variant: r.folder for r in plan_runs(sweep, Path("out"))}
    some = select_variants(sweep, ["vis", "imrl", "no_temporal"])
    assert [v.name for v in some.variants] == ["imrl", "vis", "no_temporal"]
    assert some.eval is not None and some.eval.ablations == ["no_temporal"]
    assert some.eval.policies == ["bundled", "expert"]
    assert {r.variant: r.folder for r in plan_runs(some, Path("out"))} == {
        k: whole[k] for k in ("imrl", "vis", "no_temporal")}  # fmt: skip
    rows = select_variants(sweep, ["imrl", "imagenet_frozen", "scone_like", "vis"])
    assert rows.eval is not None and rows.eval.ablations == []
    with pytest.raises(ConfigError, match="no_such_variant: no such variant; the config's are imrl, "):
        select_variants(sweep, ["imrl", "no_such_variant"])
    with pytest.raises(ConfigError, match=r"ablations of imrl \(the reference\), which is not selected"):
        select_variants(sweep, ["scone_like", "no_geometric"])


def test_imrl_sweep_with_a_variant_it_lacks_exits_2_naming_it_and_creates_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from imrl_ctrl.cli.sweep import main

    out = tmp_path / "sweep"
    assert main(["fig4", "--variants", "imrl", "imrl_typo", "--out", str(out), "--train-only"]) == 2
    err = capsys.readouterr().err
    assert "imrl-sweep: error: --variants imrl_typo: no such variant" in err and "no_geometric" in err
    assert not out.exists()


def test_train_only_may_select_ablations_without_their_reference(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from imrl_ctrl.cli.sweep import main

    monkeypatch.chdir(tmp_path)  # no data/ here: the run itself fails, after the selection was accepted
    assert main(["fig4", "--variants", "no_geometric", "--out", "sweep", "--train-only"]) == 2
    err = capsys.readouterr().err
    assert "not selected" not in err and "run no_geometric/seed-0: imrl-train exited with 2" in err
    capsys.readouterr()
    assert main(["fig4", "--variants", "no_geometric", "--out", "sweep"]) == 2  # evaluating them still needs imrl
    assert "ablations of imrl (the reference), which is not selected" in capsys.readouterr().err


def test_resampling_keeps_the_course_and_its_ends() -> None:
    x = np.array([[0.0, 1.0], [1.0, 3.0], [2.0, 5.0]])
    r = resample(x, 5)
    np.testing.assert_allclose(r[:, 0], [0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(r[:, 1], [1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(resample(x, 3), x)
    with pytest.raises(PrimitiveError, match="at least 2 steps"):
        resample(x[:1], 4)


def _primitive(offsets: np.ndarray, radius: float = 0.06) -> Primitive:
    return Primitive(offsets, "surface", True, radius, (0.15, -0.30, 0.03), 0.04, (0.5, 0.5), ("demo_0", "demo_1"))


ANCHOR = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.03]), rim_gap_m=0.04, xy=(0.5, 0.5), floor_z_m=0.006,
                     radius_m=0.06, centre_m=np.array([0.15, -0.30]), heading_rad=0.5)


def _runtime(monkeypatch: pytest.MonkeyPatch, prim: Primitive, anchor: ScoopAnchor) -> tuple[PrimitiveRuntime, list]:
    """The runtime with the camera's anchor replaced by ``anchor``; the list counts the measurements."""
    calls: list[int] = []

    def measured(*args: object) -> tuple[ScoopAnchor, bool]:
        calls.append(1)
        return anchor, True

    monkeypatch.setattr(prim_mod, "measure_anchor", measured)
    return PrimitiveRuntime(prim), calls


def _act(rt: PrimitiveRuntime, i: int) -> object:
    img = np.zeros((8, 8, 3), np.uint8)
    return rt.act(img, img, np.zeros(6), 0.1 * i, env_depth=np.zeros((8, 8), np.float32),
                  env_camera=(np.eye(3), np.eye(4)), tip=np.zeros(5))


def test_the_primitive_is_replayed_step_by_step_on_the_anchor_then_says_done(monkeypatch: pytest.MonkeyPatch) -> None:
    """Step i's target is the anchor plus offset i turned by the heading; done after the last step,
    which is held after; the anchor is measured once per scoop; a deep offset stops at the floor bound."""
    offsets = np.array([[-0.01, 0.0, 0.07, 0.1, 0.0], [0.0, 0.0, -0.01, 0.4, 0.0], [0.02, 0.005, -0.08, 0.4, 0.1],
                        [0.03, 0.0, 0.06, -0.1, 0.0]])
    rt, calls = _runtime(monkeypatch, _primitive(offsets), ANCHOR)
    ref = np.array([0.15, -0.30, 0.03, 0.0, 0.5])
    acts = [_act(rt, i) for i in range(6)]
    for i in (0, 1, 3):
        np.testing.assert_allclose(acts[i].tip_target, target_from_action(offsets[i], ref, ANCHORED), atol=1e-12)
    np.testing.assert_allclose(acts[1].tip_target[:2], [0.15, -0.30])
    along = acts[3].tip_target[:2] - ref[:2]
    np.testing.assert_allclose(along, 0.03 * np.array([np.cos(0.5), np.sin(0.5)]), atol=1e-12)
    floor = ANCHOR.floor_z_m + FLOOR_CLEARANCE_M  # offset 2 asks for 5 cm under the surface: 3 mm under the floor
    assert acts[2].tip_target[2] == pytest.approx(floor)
    assert [a.done for a in acts] == [False, False, False, True, True, True]
    assert [a.progress for a in acts] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    np.testing.assert_array_equal(acts[5].tip_target, acts[3].tip_target)
    assert len(calls) == 1 and rt.scoop_point_found
    rt.reset()
    _act(rt, 0)
    assert len(calls) == 2


def test_the_primitive_keeps_the_anchored_policys_floor_bound_over_thin_food(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Fitted with bc.model.thin_food_submersion_m, the primitive's floor bound follows the food as the
    anchored policy's does (floor_clearance): over 12 mm of food the dish may go to 7 mm over the
    floor, without the option it stays at 10 mm; the option round-trips through checkpoint.json, and
    a primitive written before it reads as the constant bound."""
    import dataclasses

    deep = np.array([[0.0, 0.0, -0.05, 0.0, 0.0], [0.0, 0.0, -0.05, 0.0, 0.0]])  # 5 cm under the surface
    thin = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.006 + 0.012]), rim_gap_m=0.05, xy=(0.5, 0.5), floor_z_m=0.006,
                       radius_m=0.06, centre_m=np.array([0.15, -0.30]), heading_rad=0.0)
    rt, _ = _runtime(monkeypatch, _primitive(deep), thin)
    assert _act(rt, 0).tip_target[2] == pytest.approx(0.006 + FLOOR_CLEARANCE_M)
    following = dataclasses.replace(_primitive(deep), thin_food_submersion_m=0.006, thin_food_floor_m=0.007)
    rt, _ = _runtime(monkeypatch, following, thin)
    assert _act(rt, 0).tip_target[2] == pytest.approx(0.006 + 0.007) and rt.floor_clearance_m == pytest.approx(0.007)
    following.save(tmp_path / "vis")
    back = Primitive.load(tmp_path / "vis")
    assert back.thin_food_submersion_m == 0.006 and back.thin_food_floor_m == 0.007
    doc = json.loads((tmp_path / "vis" / "checkpoint.json").read_text())
    del doc["config"]["thin_food_submersion_m"], doc["config"]["thin_food_floor_m"]
    (tmp_path / "vis" / "checkpoint.json").write_text(json.dumps(doc))
    assert Primitive.load(tmp_path / "vis").thin_food_submersion_m is None


def test_in_a_smaller_bowl_the_primitive_is_scaled_down_horizontally(monkeypatch: pytest.MonkeyPatch) -> None:
    offsets = np.array([[0.0, 0.0, 0.02, 0.0, 0.0], [0.02, 0.0, 0.02, 0.0, 0.0]])
    small = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.03]), rim_gap_m=0.04, xy=(0.5, 0.5), floor_z_m=0.006,
                        radius_m=0.045, centre_m=np.array([0.15, -0.30]), heading_rad=0.0)
    rt, _ = _runtime(monkeypatch, _primitive(offsets, radius=0.06), small)
    _act(rt, 0)
    t = _act(rt, 1).tip_target
    assert t[0] - 0.15 == pytest.approx(0.02 * 0.045 / 0.06) and t[2] == pytest.approx(0.05)


def test_a_primitive_round_trips_and_make_policy_runs_it_a_bad_one_is_a_clear_error(tmp_path: Path) -> None:
    offsets = np.array([[0.0, 0.0, 0.02, 0.1, 0.0], [0.01, 0.0, -0.01, 0.3, 0.05], [0.02, 0.0, 0.05, -0.1, 0.0]])
    p = _primitive(offsets)
    p.save(tmp_path / "vis")
    back = Primitive.load(tmp_path / "vis")
    np.testing.assert_allclose(back.offsets, offsets)
    assert back.demos == p.demos and back.train_radius_m == p.train_radius_m and is_primitive(tmp_path / "vis")
    policy, desc = make_policy(str(tmp_path / "vis"), 10.0, 0)
    assert isinstance(policy, LearnedPolicy) and isinstance(policy.runtime, PrimitiveRuntime)
    assert desc.startswith("Vis baseline") and "3 steps from 2 demos" in desc
    doc = json.loads((tmp_path / "vis" / "checkpoint.json").read_text())
    doc["config"]["offsets"] = [[0.0, 0.0]]
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(PolicySpecError, match=r"offsets must be \(L >= 2, 5\)"):
        make_policy(str(tmp_path / "bad"), 10.0, 0)
    del doc["config"]["train_radius_m"]
    doc["config"]["offsets"] = offsets.tolist()
    (tmp_path / "bad" / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="missing or bad 'train_radius_m'"):
        Primitive.load(tmp_path / "bad")
    assert not is_primitive(tmp_path / "nowhere")
