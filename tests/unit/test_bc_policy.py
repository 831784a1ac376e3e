"""The BC policy network, its checkpoint and runtime, on a tiny random model (small_cnn encoder)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from imrl_ctrl.policy_factory import LearnedPolicy, PolicySpecError, make_policy
from imrl_ctrl.types import Frames, Observation, frozen_array
from policies.bc import BCNet, PolicyModel, policy_model_from
from policies.bc_train import round_to_storage, save_policy
from policies.checkpoint import CheckpointError, save_checkpoint
from policies.config import BCModelConfig, BCTrainConfig, RepresentationTrainConfig
from policies.runtime import BCRuntime, load_policy_model, load_runtime
from policies.train import build_model

REP = RepresentationTrainConfig.model_validate({"encoder": {"kind": "small_cnn", "input_size_px": 32}})


def _model(bc: BCTrainConfig, seed: int = 0) -> PolicyModel:
    torch.manual_seed(seed)
    rep = build_model(REP, 3)
    m = policy_model_from(rep, bc.model, REP.encoder.input_size_px)
    with torch.no_grad():
        m.bc.q_mean.copy_(torch.tensor([0.7, -1.0, 1.5, 1.4, 1.0, -0.5]))
        m.bc.q_std.fill_(0.2)
        m.bc.act_std.fill_(0.05)
        m.bc.t_scale.fill_(7.0)
    round_to_storage(m, bc.storage)
    return m.eval()


def _save(tmp: Path, bc: BCTrainConfig, seed: int = 0, max_steps: int = 80) -> tuple[PolicyModel, Path]:
    m = _model(bc, seed)
    folder = tmp / "policy"
    save_policy(folder, m, REP, bc, ["cereal", "jello", "water"], max_steps, [0.5, 0.45],
                {"path": "x.hdf5", "train": ["demo_0"], "valid": []}, {"history": []})
    return m, folder


def _frames(n: int, seed: int = 1) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    q0 = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    return [
        (rng.integers(0, 255, (48, 48, 3), dtype=np.uint8), rng.integers(0, 255, (48, 48, 3), dtype=np.uint8),
         q0 + 0.01 * i)
        for i in range(n)
    ]


def _run(rt: BCRuntime, frames: list, seed: int | None = None) -> np.ndarray:
    rt.reset(seed=seed)
    return np.stack([rt.act(w, e, q, 0.1 * i).q_target for i, (w, e, q) in enumerate(frames)])


def test_network_output_shapes_and_normalisation_buffers_are_saved() -> None:
    bc = BCTrainConfig()
    m = _model(bc)
    b, k = 4, bc.model.frames
    out = m.bc(torch.randn(b, k, m.encoder.out_dim), torch.randn(b, m.encoder.out_dim), torch.rand(b, 2),
               torch.randn(b, k, 6), torch.rand(b))
    assert out.mixture.means.shape == (b, bc.model.modes, 6) and out.progress_logit.shape == (b,)
    assert {"bc.q_mean", "bc.q_std", "bc.act_mean", "bc.act_std", "bc.t_scale"} <= set(m.state_dict())
    # the z heads are the representation's own modules: BC fine-tunes them, nothing is copied
    assert isinstance(m.bc, BCNet) and "bc.heads.vp_proj.0.weight" in m.state_dict()


@pytest.mark.parametrize("storage", ["fp16", "fp32"])
def test_save_then_load_gives_identical_actions(tmp_path: Path, storage: str) -> None:
    bc = BCTrainConfig.model_validate({"storage": storage})
    m, folder = _save(tmp_path, bc)
    frames = _frames(6)
    doc = load_policy_model(folder)[1]
    a = _run(BCRuntime(m, doc), frames)
    b = _run(load_runtime(folder), frames)
    np.testing.assert_array_equal(a, b)
    size = (folder / "model.safetensors").stat().st_size
    n = sum(t.numel() for t in m.state_dict().values())
    assert size < n * (2.2 if storage == "fp16" else 4.2)  # fp16 storage really halves the file


def test_actions_depend_on_the_inputs_and_history_resets(tmp_path: Path) -> None:
    _, folder = _save(tmp_path, BCTrainConfig())
    rt = load_runtime(folder)
    frames = _frames(5)
    a = _run(rt, frames)
    assert np.isfinite(a).all() and not np.allclose(a[0], a[-1])
    np.testing.assert_array_equal(_run(rt, frames), a)  # reset forgets the previous scoop entirely
    assert not np.allclose(_run(rt, _frames(5, seed=2)), a)


def test_sampled_actions_are_seeded(tmp_path: Path) -> None:
    _, folder = _save(tmp_path, BCTrainConfig())
    rt = load_runtime(folder, sample=True)
    frames = _frames(4)
    a, b, c = _run(rt, frames, seed=3), _run(rt, frames, seed=3), _run(rt, frames, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    det = _run(load_runtime(folder), frames)
    assert not np.allclose(a, det)


def test_done_at_max_steps_when_progress_never_gets_there(tmp_path: Path) -> None:
    bc = BCTrainConfig()
    m = _model(bc)
    with torch.no_grad():
        m.bc.progress.weight.zero_()
        m.bc.progress.bias.fill_(-8.0)  # progress ~ 0.0003
    folder = tmp_path / "p"
    save_policy(folder, m, REP, bc, ["a"], 7, [0.5, 0.5], {}, {})
    rt = load_runtime(folder)
    done = [rt.act(w, e, q, 0.1 * i).done for i, (w, e, q) in enumerate(_frames(8))]
    assert done == [False] * 6 + [True, True]


def test_done_once_progress_reaches_the_threshold(tmp_path: Path) -> None:
    bc = BCTrainConfig()
    m = _model(bc)
    with torch.no_grad():
        m.bc.progress.weight.zero_()
        m.bc.progress.bias.fill_(4.0)  # progress 0.982 >= 0.95
    folder = tmp_path / "p"
    save_policy(folder, m, REP, bc, ["a"], 50, [0.5, 0.5], {}, {})
    w, e, q = _frames(1)[0]
    a = load_runtime(folder).act(w, e, q, 0.0)
    assert a.done and a.progress == pytest.approx(0.982, abs=1e-3)


def test_no_food_seen_uses_the_demos_mean_scoop_point(tmp_path: Path) -> None:
    _, folder = _save(tmp_path, BCTrainConfig())
    rt = load_runtime(folder)
    grey = np.full((48, 48, 3), 120, np.uint8)
    rt.act(grey, grey, _frames(1)[0][2], 0.0)
    assert rt.scoop_point_found is False and rt._xy == (0.5, 0.45)


def test_bad_joint_input_is_an_error(tmp_path: Path) -> None:
    _, folder = _save(tmp_path, BCTrainConfig())
    w, e, _ = _frames(1)[0]
    with pytest.raises(ValueError, match="6 finite joint positions"):
        load_runtime(folder).act(w, e, np.full(6, np.nan), 0.0)


def test_a_representation_checkpoint_is_not_a_policy(tmp_path: Path) -> None:
    rep = build_model(REP, 3)
    save_checkpoint(tmp_path / "rep", rep, {"train": REP.model_dump(mode="json"), "foods": ["a"]}, {})
    with pytest.raises(CheckpointError, match="not a policy"):
        load_runtime(tmp_path / "rep")
    with pytest.raises(PolicySpecError, match="not a policy"):
        make_policy(str(tmp_path / "rep"), 10.0, 0)


def test_learned_policy_adapter_returns_joint_targets(tmp_path: Path) -> None:
    _, folder = _save(tmp_path, BCTrainConfig())
    policy, desc = make_policy(str(folder), 10.0, 0)
    assert isinstance(policy, LearnedPolicy) and policy.needs_frames and "deterministic" in desc
    w, e, q = _frames(1)[0]
    obs = Observation(t=1.0, q=frozen_array(q), dq=frozen_array(np.zeros(6)), q_history=frozen_array(q[None]),
                      frames=Frames(wrist=frozen_array(w[None], dtype=np.uint8), env=frozen_array(e, dtype=np.uint8),
                                    t=frozen_array([1.0])))
    policy.reset(seed=0)
    target = policy.act(obs)
    assert target is not None and target.q.shape == (6,) and target.t_obs == 1.0 and not target.done
    assert policy.plan_info["scoop_point_found"] is not None  # what the run's events record per scoop
    with pytest.raises(ValueError, match="camera frames"):
        policy.act(Observation(t=1.0, q=obs.q, dq=obs.dq, q_history=obs.q_history))


def test_bc_config_rejects_unknown_keys() -> None:
    with pytest.raises(ValueError, match="modez"):
        BCTrainConfig.model_validate({"model": {"modez": 3}})
    assert BCModelConfig().action == "absolute"


def test_z_dropout_acts_in_training_only() -> None:
    bc = BCTrainConfig.model_validate({"model": {"z_dropout": 0.5}})
    m = _model(bc)
    args = (torch.randn(3, 2, m.encoder.out_dim), torch.randn(3, m.encoder.out_dim), torch.rand(3, 2),
            torch.randn(3, 2, 6), torch.rand(3))
    m.bc.eval()
    a, b = m.bc(*args).mixture.means, m.bc(*args).mixture.means
    assert torch.equal(a, b)
    m.bc.train()
    torch.manual_seed(1)
    assert not torch.allclose(m.bc(*args).mixture.means, a)


def test_training_draws_each_frame_from_its_augmented_copies_and_evaluation_sees_the_clean_ones() -> None:
    from policies.bc_train import BCData, _features

    n, f, copies = 40, 3, 2
    # views[c, i] = 10 i + c: the copy and the step can be read back from any feature
    views = (torch.arange(n)[None, :, None] * 10.0 + torch.arange(copies + 1)[:, None, None]).expand(-1, -1, f)
    z = torch.zeros(n)
    data = BCData(wrist_f=views[0], env_f=views[0], q=torch.zeros(n, 6), actions=torch.zeros(n, 6),
                  tip=torch.zeros(n, 5), tip_targets=torch.zeros(n, 5), anchor=torch.zeros(n, 5), level=z,
                  t_rel=z, xy=torch.zeros(n, 2), progress=z, hist=torch.stack([(torch.arange(n) - 1).clamp(min=0),
                  torch.arange(n)], dim=1), demos=["d"], lengths=[n], scoop_point_found=[True], radius=[0.06],
                  wrist_views=views.clone(), env_views=views.clone())
    idx = torch.arange(n)
    h = data.hist[idx]
    wrist, env = _features(data, idx, h, None)
    assert torch.equal(wrist, views[0][h]) and torch.equal(env, views[0])  # evaluation: the clean frames
    wrist, env = _features(data, idx, h, torch.Generator().manual_seed(0))
    copy_w, copy_e = wrist[..., 0] - 10.0 * h, env[:, 0] - 10.0 * idx
    assert torch.equal(wrist[..., 0], wrist[..., -1])  # one frame's features come from one copy
    assert set(copy_w.unique().tolist()) == {0.0, 1.0, 2.0} and set(copy_e.unique().tolist()) == {0.0, 1.0, 2.0}
    assert not torch.equal(copy_w[:, 0], copy_w[:, 1])  # each frame of a history draws its own copy


def _anchored_obs(q0: np.ndarray) -> Observation:
    """An observation at q0 from a camera 0.5 m above (x, y) of the tip looking down, the "food" (all
    of the image) at z 0."""
    from imrl_ctrl.sim.planning import tip_params
    from imrl_ctrl.types import CameraModel

    tip0 = tip_params(q0)
    K = np.array([[40.0, 0.0, 24.0], [0.0, 40.0, 24.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [tip0[0], tip0[1], 0.5]
    img = np.full((48, 48, 3), 200, dtype=np.uint8)
    frames = Frames(wrist=frozen_array(img[None], dtype=np.uint8), env=frozen_array(img, dtype=np.uint8),
                    t=frozen_array([1.0]), env_depth=np.full((48, 48), 0.5, dtype=np.float32),
                    env_camera=CameraModel(K=K, T_base_cam=T))
    return Observation(t=1.0, q=frozen_array(q0), dq=frozen_array(np.zeros(6)), q_history=frozen_array(q0[None]),
                       frames=frames)


def test_an_anchored_policy_outputs_tip_poses_that_the_adapter_turns_into_joint_targets(tmp_path: Path) -> None:
    """The anchored runtime's tip pose is the anchor (measured from depth) plus the mixture's offset,
    and the adapter's joint target puts the tip there (FK of the IK)."""
    from imrl_ctrl.sim.planning import tip_params

    bc = BCTrainConfig.model_validate({"model": {"action": "anchored"}})
    m = _model(bc)
    assert m.bc.act_mean.shape == (5,) and m.bc.x_mean.shape == (bc.model.frames * 5 + 1,)
    q0 = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    tip0 = tip_params(q0)
    with torch.no_grad():  # offsets that keep the tip near where it is: a pose the arm reaches
        m.bc.act_mean.copy_(torch.tensor([0.0, 0.0, tip0[2], tip0[3], tip0[4]], dtype=torch.float32))
        m.bc.act_std.fill_(1e-3)
    folder = tmp_path / "policy"
    save_policy(folder, m, REP, bc, ["a"], 20, [0.5, 0.5], {}, {}, default_anchor_m=[0.1, -0.3, 0.0])
    policy, _ = make_policy(str(folder), 10.0, 0)
    assert isinstance(policy, LearnedPolicy)
    obs = _anchored_obs(q0)
    frames = obs.frames
    assert frames is not None
    policy.reset(seed=0)
    target = policy.act(obs)
    assert target is not None
    anchor = policy.runtime.anchor
    assert anchor is not None
    assert policy.plan_info["anchor_m"] == [round(float(v), 4) for v in anchor.point_m]
    assert policy.plan_info["food_depth_m"] == round(float(anchor.point_m[2] - anchor.floor_z_m), 4)
    assert "reference_group" not in policy.plan_info  # no reference scoop
    reached = tip_params(np.asarray(target.q))
    expected = np.array([*anchor.point_m, 0.0, 0.0]) + m.bc.act_mean.double().numpy()
    np.testing.assert_allclose(reached, expected, atol=0.02)  # within the mixture's spread around its mean
    # a demonstrated offset far below the food: the tip stays FLOOR_CLEARANCE_M over the estimated floor
    from policies.runtime import FLOOR_CLEARANCE_M

    with torch.no_grad():
        policy.runtime.model.bc.act_mean[2] = -1.0
    policy.runtime.reset(seed=0)
    a = policy.runtime.act(t=1.0, **policy.runtime_inputs(obs))
    assert a.tip_target is not None and a.q_target is None
    floor = policy.runtime.anchor.floor_z_m
    assert a.tip_target[2] == pytest.approx(floor + FLOOR_CLEARANCE_M)  # level dish: the tip is lowest
    # tipped up (pitch < 0) the dish's back is its lowest point: the tip is raised to keep it clear
    from imrl_ctrl.sim.robot import DISH_TIP_FROM_BACK_M
    from policies.runtime import DISH_LENGTH_M

    assert DISH_LENGTH_M == DISH_TIP_FROM_BACK_M  # policies/ cannot import imrl_ctrl: the two must agree
    with torch.no_grad():
        policy.runtime.model.bc.act_mean[3] = -0.2
    policy.runtime.reset(seed=0)
    a = policy.runtime.act(t=1.0, **policy.runtime_inputs(obs))
    assert a.tip_target is not None and a.tip_target[3] < -0.19
    back_z = a.tip_target[2] + DISH_LENGTH_M * np.sin(a.tip_target[3])
    assert back_z == pytest.approx(floor + FLOOR_CLEARANCE_M)
    no_depth = Frames(wrist=frames.wrist, env=frames.env, t=frames.t)
    policy.reset(seed=0)
    with pytest.raises(ValueError, match="depth"):
        policy.act(Observation(t=1.0, q=obs.q, dq=obs.dq, q_history=obs.q_history, frames=no_depth))



def test_an_anchored_frame_that_turns_with_the_heading_puts_the_offset_along_it(tmp_path: Path) -> None:
    """anchor_heading: the mixture's x offset lies along the scoop's measured heading and its yaw is
    relative to it; the transform and its inverse agree on numpy and torch, and a heading of 0 is the
    base frame's offset (the policies trained before the option)."""
    from policies.bc import ANCHORED, action_from_target, target_from_action

    rng = np.random.default_rng(0)
    tips = np.concatenate([rng.normal(0, 0.05, (9, 3)), rng.uniform(-3.0, 3.0, (9, 2))], axis=1)
    refs = np.concatenate([rng.normal(0, 0.05, (9, 3)), np.zeros((9, 1)), rng.uniform(-3.0, 3.0, (9, 1))], axis=1)
    a = action_from_target(tips, refs, ANCHORED)
    assert np.abs(a[:, 4]).max() <= np.pi  # the yaw relative to the heading, wrapped
    back = target_from_action(a, refs, ANCHORED)
    np.testing.assert_allclose(back[:, :4], tips[:, :4], atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[:, 4] - tips[:, 4]))), 0.0, atol=1e-12)
    np.testing.assert_allclose(action_from_target(torch.tensor(tips), torch.tensor(refs), ANCHORED).numpy(), a)
    flat = refs.copy()
    flat[:, 4] = 0.0
    np.testing.assert_allclose(action_from_target(tips, flat, ANCHORED)[:, :4], (tips - flat)[:, :4])
    # along a heading of 90 deg, 1 cm ahead is +y in the base frame
    north = np.array([0.0, 0.0, 0.0, 0.0, np.pi / 2])
    ahead = target_from_action(np.array([0.01, 0.0, 0.0, 0.0, 0.0]), north, ANCHORED)
    np.testing.assert_allclose(ahead, [0.0, 0.01, 0.0, 0.0, np.pi / 2], atol=1e-12)
    with pytest.raises(ValueError, match="anchor_heading"):
        BCModelConfig.model_validate({"action": "delta", "anchor_heading": True})

    from imrl_ctrl.sim.planning import tip_params

    bc = BCTrainConfig.model_validate({"model": {"action": "anchored", "anchor_heading": True}})
    m = _model(bc)
    q0 = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    tip0 = tip_params(q0)
    with torch.no_grad():  # 2 cm ahead along the heading, the yaw 0.1 rad off it
        m.bc.act_mean.copy_(torch.tensor([0.02, 0.0, tip0[2], tip0[3], 0.1], dtype=torch.float32))
        m.bc.act_std.fill_(1e-6)
    folder = tmp_path / "policy"
    save_policy(folder, m, REP, bc, ["a"], 20, [0.5, 0.5], {}, {}, default_anchor_m=[0.1, -0.3, 0.0])
    rt = load_runtime(folder)
    obs = _anchored_obs(q0)
    rt.reset(seed=0)
    lp = LearnedPolicy(rt, "x")
    out = rt.act(t=1.0, **lp.runtime_inputs(obs))
    anchor = rt.anchor
    assert anchor is not None and out.tip_target is not None
    h = anchor.heading_rad
    assert h != 0.0
    want_xy = anchor.point_m[:2] + 0.02 * np.array([np.cos(h), np.sin(h)])
    np.testing.assert_allclose(out.tip_target[:2], want_xy, atol=1e-4)
    assert out.tip_target[4] == pytest.approx(np.angle(np.exp(1j * (h + 0.1))), abs=1e-4)


def test_a_floor_anchored_policy_dives_relative_to_the_floor_and_sees_the_food_height(tmp_path: Path) -> None:
    """anchor_z: floor: the tip's height is relative to the estimated floor under the scoop point, and
    the level input is the food's height over the floor; so the same network output puts the tip at
    the same height over the floor in a thin and a thick layer of food (surface: at the same depth
    below the food). Where no food is seen, the default anchor keeps the demos' floor and food height."""
    from policies.scene_anchor import ScoopAnchor

    thin = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.020]), rim_gap_m=0.034, xy=(0.5, 0.5), floor_z_m=0.006)
    thick = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.040]), rim_gap_m=0.028, xy=(0.5, 0.5), floor_z_m=0.006)
    ref, level = thin.reference("floor")
    np.testing.assert_allclose(ref, [0.15, -0.30, 0.006])
    assert level == pytest.approx(0.014)
    ref, level = thin.reference("surface")
    np.testing.assert_allclose(ref, thin.point_m)
    assert level == pytest.approx(0.034)
    with pytest.raises(ValueError, match="anchor_z"):
        thin.reference("rim")
    with pytest.raises(ValueError, match="anchor_z"):
        BCModelConfig.model_validate({"action": "absolute", "anchor_z": "floor"})

    q0 = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    obs = _anchored_obs(q0)
    reached: dict[str, list[float]] = {}
    for mode in ("floor", "surface"):
        bc = BCTrainConfig.model_validate({"model": {"action": "anchored", "anchor_z": mode}})
        m = _model(bc)
        with torch.no_grad():  # 25 mm over the reference, the dish level
            m.bc.act_mean.copy_(torch.tensor([0.0, 0.0, 0.025, 0.0, 0.0], dtype=torch.float32))
            m.bc.act_std.fill_(1e-6)
        folder = tmp_path / mode
        save_policy(folder, m, REP, bc, ["a"], 20, [0.5, 0.5], {}, {}, default_anchor_m=[0.1, -0.3, 0.007],
                    default_level_m=0.02)
        rt = load_runtime(folder)
        seen: list[float] = []
        forward = rt.model.bc.forward

        def spy(*args: Any, _forward: Any = forward, _seen: list[float] = seen) -> Any:
            _seen.append(float(args[-1][0, -1]))  # the extra inputs' last entry: the level
            return _forward(*args)

        rt.model.bc.forward = spy  # type: ignore[method-assign]
        lp = LearnedPolicy(rt, mode)
        inputs = lp.runtime_inputs(obs)
        for anchor in (thin, thick):
            rt.reset(seed=0)
            rt._anchor = anchor  # the anchor this scoop measured
            out = rt.act(t=1.0, **inputs)
            assert out.tip_target is not None
            reached.setdefault(mode, []).append(float(out.tip_target[2]))
        want = [0.014, 0.034] if mode == "floor" else [0.034, 0.028]
        np.testing.assert_allclose(seen, want, atol=1e-6)
        d = rt.default_anchor
        if mode == "floor":
            assert d.floor_z_m == pytest.approx(0.007) and d.point_m[2] == pytest.approx(0.027)
        else:
            assert d.point_m[2] == pytest.approx(0.007) and d.rim_gap_m == pytest.approx(0.02)
    np.testing.assert_allclose(reached["floor"], [0.031, 0.031], atol=1e-5)  # the floor + 25 mm, both
    np.testing.assert_allclose(reached["surface"], [0.045, 0.065], atol=1e-5)  # each surface + 25 mm


def test_the_level_from_the_food_depth_is_the_demos_bowls_rim_gap_whatever_the_bowl(tmp_path: Path) -> None:
    """level_rim_over_floor_m: the level input is that height minus the food's height over the floor,
    so 30 mm of food in a deep and a shallow bowl give the network one level (the measured rim gaps
    differ: 50 and 20 mm); without it, the measured gap. A scoop where no food was found keeps the
    default anchor's stored level; the option needs surface heights."""
    from policies.scene_anchor import ScoopAnchor, level_input

    deep = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.036]), rim_gap_m=0.050, xy=(0.5, 0.5), floor_z_m=0.006)
    shallow = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.036]), rim_gap_m=0.020, xy=(0.5, 0.5), floor_z_m=0.006)
    for a in (deep, shallow):
        ref, level = level_input(a, "surface", 0.062)
        np.testing.assert_allclose(ref, a.point_m)
        assert level == pytest.approx(0.032)
        assert level_input(a, "surface", None)[1] == pytest.approx(a.rim_gap_m)
        assert level_input(a, "surface", 0.062, found=False)[1] == pytest.approx(a.rim_gap_m)
    over = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.100]), rim_gap_m=0.0, xy=(0.5, 0.5), floor_z_m=0.006)
    assert level_input(over, "surface", 0.062)[1] == 0.0  # food higher than such a rim: no negative gap
    with pytest.raises(ValueError, match="level_rim_over_floor_m needs anchor_z: surface"):
        BCModelConfig.model_validate({"action": "anchored", "anchor_z": "floor", "level_rim_over_floor_m": 0.062})
    with pytest.raises(ValueError, match="needs action: anchored"):
        BCModelConfig.model_validate({"action": "absolute", "level_rim_over_floor_m": 0.062})

    obs = _anchored_obs(np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5]))
    seen: dict[str, list[float]] = {}
    for name, value in (("measured", None), ("from depth", 0.062)):
        bc = BCTrainConfig.model_validate({"model": {"action": "anchored", "level_rim_over_floor_m": value}})
        folder = tmp_path / name.replace(" ", "_")
        save_policy(folder, _model(bc), REP, bc, ["a"], 20, [0.5, 0.5], {}, {}, default_anchor_m=[0.1, -0.3, 0.007],
                    default_level_m=0.02)
        rt = load_runtime(folder)
        forward, levels = rt.model.bc.forward, seen.setdefault(name, [])

        def spy(*args: Any, _forward: Any = forward, _seen: list[float] = levels) -> Any:
            _seen.append(float(args[-1][0, -1]))  # the extra inputs' last entry: the level
            return _forward(*args)

        rt.model.bc.forward = spy  # type: ignore[method-assign]
        inputs = LearnedPolicy(rt, name).runtime_inputs(obs)
        for anchor, found in ((deep, True), (shallow, True), (rt.default_anchor, False)):
            rt.reset(seed=0)
            rt._anchor, rt.scoop_point_found = anchor, found  # the anchor this scoop measured
            assert rt.act(t=1.0, **inputs).tip_target is not None
    np.testing.assert_allclose(seen["measured"], [0.050, 0.020, 0.02], atol=1e-6)
    np.testing.assert_allclose(seen["from depth"], [0.032, 0.032, 0.02], atol=1e-6)


def test_the_lowest_input_remembers_the_dive_in_training_and_at_run_time(tmp_path: Path) -> None:
    """lowest_input: the last extra input is the lowest tip height so far this scoop relative to the
    anchor; in training, each demo's running minimum of its measured tip (never above the newest tip
    the network sees, noise and all); at run time, the tips the runtime was given since its reset."""
    from policies.bc_train import BCData, _extra

    n = 6
    tip = torch.zeros(n, 5)
    tip[:, 2] = torch.tensor([0.15, 0.10, 0.03, 0.02, 0.06, 0.15])
    anchor = torch.zeros(n, 5)
    anchor[:, 2] = 0.03
    z = torch.zeros(n)
    data = BCData(wrist_f=torch.zeros(n, 3), env_f=torch.zeros(n, 3), q=torch.zeros(n, 6), actions=torch.zeros(n, 6),
                  tip=tip, tip_targets=tip.clone(), anchor=anchor, level=z, t_rel=z, xy=torch.zeros(n, 2),
                  progress=z, hist=torch.stack([(torch.arange(n) - 1).clamp(min=0), torch.arange(n)], dim=1),
                  demos=["d"], lengths=[n], scoop_point_found=[True], radius=[0.06],
                  low=torch.cummin(tip[:, 2], dim=0).values)
    on = BCTrainConfig.model_validate({"model": {"action": "anchored", "lowest_input": True}})
    off = BCTrainConfig.model_validate({"model": {"action": "anchored"}})
    idx = torch.arange(n)
    x = _extra(on, data, idx, None)
    assert x is not None and x.shape == (n, 2 * 5 + 2)
    torch.testing.assert_close(x[:, -1], torch.tensor([0.12, 0.07, 0.0, -0.01, -0.01, -0.01]))
    assert _extra(off, data, idx, None).shape == (n, 2 * 5 + 1)  # type: ignore[union-attr]
    noise = torch.full((n, 2, 5), 0.05)
    noise[:, -1, 2] = -0.04
    xn = _extra(on, data, idx, noise)
    assert xn is not None and bool((xn[:, -1] <= xn[:, 5 + 2] + 1e-9).all())  # never above the newest tip (its z)
    with pytest.raises(ValueError, match="lowest_input"):
        BCModelConfig.model_validate({"action": "delta", "lowest_input": True})

    m = _model(on)
    assert m.bc.extra_dim == 2 * 5 + 2
    folder = tmp_path / "policy"
    save_policy(folder, m, REP, on, ["a"], 20, [0.5, 0.5], {}, {}, default_anchor_m=[0.1, -0.3, 0.0])
    rt = load_runtime(folder)
    seen: list[float] = []
    forward = rt.model.bc.forward

    def spy(*args: Any) -> Any:
        seen.append(float(args[-1][0, -1]))
        return forward(*args)

    rt.model.bc.forward = spy  # type: ignore[method-assign]
    from policies.scene_anchor import ScoopAnchor

    img = np.zeros((48, 48, 3), dtype=np.uint8)
    q = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    for scoop in range(2):
        rt.reset(seed=0)
        rt._anchor = ScoopAnchor(point_m=np.array([0.15, -0.3, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), floor_z_m=0.006)
        for i, height in enumerate([0.15, 0.05, 0.09] if scoop == 0 else [0.12]):
            rt.act(img, img, q, 0.1 * i, tip=np.array([0.15, -0.3, height, 0.0, 0.0]))
    np.testing.assert_allclose(seen, [0.12, 0.02, 0.02, 0.09], atol=1e-6)  # a new scoop forgets the old dive


def _save_fixed_offset(
    folder: Path, cfg: BCTrainConfig, offset: list[float], max_steps: int = 20, **reference: Any
) -> Path:
    """An anchored policy whose mixture always answers ``offset`` (5,), saved to ``folder`` with
    ``reference`` (save_policy's reference_scoop_m, reference_edges_m)."""
    m = _model(cfg)
    with torch.no_grad():
        m.bc.act_std.fill_(1e-6)
        m.bc.act_mean.copy_(torch.tensor(offset))
    save_policy(folder, m, REP, cfg, ["a"], max_steps, [0.5, 0.5], {}, {}, default_anchor_m=[0.1, -0.3, 0.0],
                **reference)
    return folder


def _fixed_offset_runtime(
    folder: Path, cfg: BCTrainConfig, offset: list[float], max_steps: int = 20, **reference: Any
) -> Any:
    """``_save_fixed_offset``'s policy, loaded."""
    return load_runtime(_save_fixed_offset(folder, cfg, offset, max_steps, **reference))


def test_the_reference_scoop_is_the_demos_median_and_the_mixture_learns_the_corrections(tmp_path: Path) -> None:
    """reference_scoop: the reference is the demos' median scoop in the anchor's frame (each demo
    resampled to the median length); the mixture's target is the demonstrated pose less the
    reference at the step's index in its demo (its last pose after it), which the network also
    sees; at run time the tip target is the anchor plus the network's correction plus the
    reference at the runtime's step, and a checkpoint without the reference is a clear error."""
    from policies.bc_train import BCData, _extra, _targets, reference_scoop
    from policies.checkpoint import CheckpointError

    lengths = [3, 3, 5]  # three demos, anchors at the origin with no heading: offsets = tip targets
    n = sum(lengths)
    tt = torch.zeros(n, 5)
    tt[:, 2] = torch.tensor([0.10, 0.00, 0.08, 0.12, 0.02, 0.10, 0.20, 0.05, 0.10, 0.15, 0.20])
    z = torch.zeros(n)
    hist = torch.stack([torch.arange(n), torch.arange(n)], dim=1)
    data = BCData(wrist_f=torch.zeros(n, 3), env_f=torch.zeros(n, 3), q=torch.zeros(n, 6), actions=torch.zeros(n, 6),
                  tip=tt.clone(), tip_targets=tt, anchor=torch.zeros(n, 5), level=z, t_rel=z, xy=torch.zeros(n, 2),
                  progress=z, hist=hist, demos=["a", "b", "c"], lengths=lengths, scoop_point_found=[True] * 3,
                  radius=[0.06] * 3)
    data.reference = [reference_scoop(data)]
    # demo c resampled to 3 steps: 0.20, 0.10, 0.20; the per-step median of the three demos
    torch.testing.assert_close(data.reference[0][:, 2], torch.tensor([0.12, 0.02, 0.10]))
    on = BCTrainConfig.model_validate({"model": {"action": "anchored", "reference_scoop": True}})
    idx = torch.arange(n)
    tgt = _targets(on, data, idx, data.anchor)
    ref_z = torch.tensor([0.12, 0.02, 0.10, 0.12, 0.02, 0.10, 0.12, 0.02, 0.10, 0.10, 0.10])  # c's steps 3, 4: the last
    torch.testing.assert_close(tgt[:, 2], tt[:, 2] - ref_z)
    x = _extra(on, data, idx, None)
    assert x is not None and x.shape == (n, 2 * 5 + 1 + 5)
    torch.testing.assert_close(x[:, -5:], data.reference_at(idx))
    with pytest.raises(ValueError, match="reference_scoop"):
        BCModelConfig.model_validate({"action": "absolute", "reference_scoop": True})

    folder = tmp_path / "policy"
    rt = _fixed_offset_runtime(folder, on, [0.0, 0.0, 0.01, 0.0, 0.0], reference_scoop_m=[data.reference[0].tolist()])
    assert rt.model.bc.extra_dim == 2 * 5 + 1 + 5
    from policies.scene_anchor import ScoopAnchor

    img = np.zeros((48, 48, 3), dtype=np.uint8)
    q = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    rt.reset(seed=0)
    rt._anchor = ScoopAnchor(point_m=np.array([0.15, -0.3, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), floor_z_m=-0.5)
    heights = [rt.act(img, img, q, 0.1 * i, tip=np.array([0.15, -0.3, 0.1, 0.0, 0.0])).tip_target[2]
               for i in range(5)]
    np.testing.assert_allclose(heights, 0.03 + 0.01 + np.array([0.12, 0.02, 0.10, 0.10, 0.10]), atol=1e-4)
    doc = json.loads((folder / "checkpoint.json").read_text())
    del doc["config"]["reference_scoop_m"]
    (folder / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="reference_scoop_m"):
        load_runtime(folder)


def test_the_fallback_scoop_takes_over_only_a_scoop_the_network_would_end_without_one(tmp_path: Path) -> None:
    """fallback_scoop: a scoop whose spoon has been below the rim stays the network's (done included);
    where it has not, the network turning back up (5 mm over the lowest tip) or saying done hands the
    rest of the scoop to the fallback scoop, joined where it passes the spoon's height and done after
    its last step, unless it would end after 1.3 x max_steps; fallback_stall_steps also hands over a
    spoon held still below the rim short of its target (not one that waits where it is asked to be),
    joined at the fallback's pose nearest it after its dive. The events and the targets' phase say
    which; the options and the checkpoint are checked."""
    from policies.scene_anchor import ScoopAnchor

    fb = [[0.0, 0.0, 0.12, 0.0, 0.0], [0.0, 0.0, 0.06, 0.0, 0.0], [0.0, 0.0, -0.01, 0.0, 0.0],
          [0.02, 0.0, -0.01, 0.0, 0.0], [0.03, 0.0, 0.10, 0.0, 0.0]]
    img = np.zeros((48, 48, 3), dtype=np.uint8)
    q = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    anchor = ScoopAnchor(point_m=np.array([0.15, -0.3, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), floor_z_m=-0.5)

    def run(rt: Any, heights: list[float]) -> list[Any]:
        rt.reset(seed=0)
        rt._anchor = anchor  # the rim at 0.06 m, no wall or floor bound
        return [rt.act(img, img, q, 0.1 * i, tip=np.array([0.15, -0.3, z, 0.0, 0.0])) for i, z in enumerate(heights)]

    cfg = BCTrainConfig.model_validate({"model": {"action": "anchored", "fallback_scoop": True}})
    # the network always asks for the anchor + 100 mm (0.13 m), over the rim; done at step 10 (max_steps)
    folder = _save_fixed_offset(tmp_path / "policy", cfg, [0.0, 0.0, 0.10, 0.0, 0.0], 10, fallback_scoop_m=fb)
    policy, _ = make_policy(str(folder), 10.0, 0)
    assert isinstance(policy, LearnedPolicy)
    rt = policy.runtime
    acts = run(rt, [0.20, 0.15, 0.05] + [0.04] * 7)  # the spoon went below the rim: the network's, to its done
    assert rt.fallback is None and policy.plan_info["fallback"] is None
    np.testing.assert_allclose([a.tip_target[2] for a in acts], [0.13] * 10, atol=1e-4)
    assert [a.done for a in acts] == [False] * 9 + [True]

    acts = run(rt, [0.20, 0.12, 0.11, 0.10, 0.09])  # turns back up at 0.12: 0.13 > 0.12 + 0.005
    assert rt.fallback == "hover" and rt.fallback_join == 1  # the fallback's first pose under 0.12 (0.09)
    assert policy.plan_info["fallback"] == "hover" and policy.plan_info["fallback_join"] == 1
    target = policy.act(_anchored_obs(q))  # the scoop's targets say so (the eval's policy_phase)
    assert target is not None and target.phase == "fallback"
    np.testing.assert_allclose([a.tip_target[2] for a in acts], [0.13, 0.09, 0.02, 0.02, 0.13], atol=1e-4)
    np.testing.assert_allclose(acts[3].tip_target[0], 0.17, atol=1e-4)
    assert [a.done for a in acts] == [False, False, False, False, True]

    acts = run(rt, [0.20] * 10)  # done at step 10 without a rise: the fallback would end at 10 + 5 > 1.3 x 10
    assert rt.fallback is None and rt.fallback_join is None and acts[-1].done  # too late: the network's done

    says_done = _fixed_offset_runtime(tmp_path / "done", cfg, [0.0, 0.0, 0.04, 0.0, 0.0], 10, fallback_scoop_m=fb)
    acts = run(says_done, [0.07] * 11)  # over the rim, asked to stay there; done at step 10, joined at 0.02
    assert says_done.fallback == "hover" and says_done.fallback_join == 2  # ends at 10 + 3 <= 13
    np.testing.assert_allclose([a.tip_target[2] for a in acts], [0.07] * 9 + [0.02, 0.02], atol=1e-4)
    np.testing.assert_allclose(acts[10].tip_target[0], 0.17, atol=1e-4)
    assert not any(a.done for a in acts)

    stall = BCTrainConfig.model_validate({"model": {"action": "anchored", "fallback_scoop": True,
                                                    "fallback_stall_steps": 2}})
    rt = _fixed_offset_runtime(tmp_path / "stall", stall, [0.0, 0.0, -0.02, 0.0, 0.0], 20, fallback_scoop_m=fb)
    acts = run(rt, [0.05, 0.05 + 0.0005, 0.05, 0.05])  # still 40 mm short of its target 2 steps, on the 3rd act
    assert rt.fallback == "stall" and rt.fallback_join == 2  # the dive's first pose, the nearest after it
    np.testing.assert_allclose([a.tip_target[2] for a in acts], [0.01, 0.01, 0.02, 0.02], atol=1e-4)
    np.testing.assert_allclose(acts[3].tip_target[0], 0.17, atol=1e-4)
    acts = run(rt, [0.05, 0.04, 0.03, 0.02])  # moving: the network's
    assert rt.fallback is None
    np.testing.assert_allclose([a.tip_target[2] for a in acts], [0.01] * 4, atol=1e-4)
    waits = _fixed_offset_runtime(tmp_path / "waits", stall, [0.0, 0.0, 0.02, 0.0, 0.0], 20, fallback_scoop_m=fb)
    acts = run(waits, [0.05] * 6)  # still, but where it is asked to be (0.05): the network waits, no stall
    assert waits.fallback is None
    np.testing.assert_allclose([a.tip_target[2] for a in acts], [0.05] * 6, atol=1e-4)

    with pytest.raises(ValueError, match="fallback_stall_steps needs fallback_scoop"):
        BCModelConfig.model_validate({"action": "anchored", "fallback_stall_steps": 3})
    with pytest.raises(ValueError, match="fallback_scoop: true needs action: anchored"):
        BCModelConfig.model_validate({"fallback_scoop": True})
    doc = json.loads((folder / "checkpoint.json").read_text())
    del doc["config"]["fallback_scoop_m"]
    (folder / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="fallback_scoop_m"):
        load_runtime(folder)


def test_a_bounded_residual_stays_within_its_bound_of_the_reference_and_ends_with_it(tmp_path: Path) -> None:
    """residual_bound_m/_rad clip the network's offset from the reference scoop per dimension (0:
    the reference replayed); reference_timing ends the scoop with the reference's last step, whatever
    the progress head says; both need reference_scoop."""
    from policies.runtime import bound_residual
    from policies.scene_anchor import ScoopAnchor

    off = np.array([0.03, -0.002, -0.05, 0.4, -0.1])
    np.testing.assert_allclose(bound_residual(off, 0.01, 0.2), [0.01, -0.002, -0.01, 0.2, -0.1])
    np.testing.assert_array_equal(bound_residual(off, None, None), off)
    np.testing.assert_array_equal(bound_residual(off, 0.0, 0.0), np.zeros(5))
    for key, value in (("residual_bound_m", 0.01), ("residual_bound_rad", 0.1), ("reference_timing", True)):
        with pytest.raises(ValueError, match=f"{key} needs reference_scoop"):
            BCModelConfig.model_validate({"action": "anchored", key: value})

    ref = [[0.0, 0.0, 0.10, 0.0, 0.0], [0.01, 0.0, 0.02, 0.0, 0.0], [0.02, 0.0, 0.10, 0.0, 0.0]]
    cfg = BCTrainConfig.model_validate({"model": {"action": "anchored", "reference_scoop": True,
                                                  "residual_bound_m": 0.005, "reference_timing": True}})
    # 30 mm up: bounded to 5 mm
    rt = _fixed_offset_runtime(tmp_path / "policy", cfg, [0.0, 0.0, 0.03, 0.0, 0.0], reference_scoop_m=[ref])
    img = np.zeros((48, 48, 3), dtype=np.uint8)
    q = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    rt.reset(seed=0)
    rt._anchor = ScoopAnchor(point_m=np.array([0.15, -0.3, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), floor_z_m=-0.5)
    acts = [rt.act(img, img, q, 0.1 * i, tip=np.array([0.15, -0.3, 0.1, 0.0, 0.0])) for i in range(3)]
    np.testing.assert_allclose([a.tip_target[2] for a in acts], 0.03 + 0.005 + np.array([0.10, 0.02, 0.10]),
                               atol=1e-4)
    assert [a.done for a in acts] == [False, False, True]  # the progress head (untrained) is not asked


def test_the_reference_waits_for_a_spoon_that_did_not_follow_and_the_step_limit_still_ends_the_scoop(
    tmp_path: Path,
) -> None:
    """reference_wait_m: the reference moves on only where the measured tip came within the bound of
    the last tip target; a tip held back (a brake) repeats the reference's step and is counted, for
    at most REFERENCE_WAIT_MAX_STEPS steps in a row, the reference's timing ends the scoop at its
    last step, and max_steps ends a scoop held forever."""
    from policies.scene_anchor import ScoopAnchor

    with pytest.raises(ValueError, match="reference_wait_m needs reference_scoop"):
        BCModelConfig.model_validate({"action": "anchored", "reference_wait_m": 0.008})
    ref = [[0.0, 0.0, z, 0.0, 0.0] for z in (0.10, 0.07, 0.04, 0.02)]
    cfg = BCTrainConfig.model_validate({"model": {"action": "anchored", "reference_scoop": True,
                                                  "reference_timing": True, "reference_wait_m": 0.008}})
    rt = _fixed_offset_runtime(tmp_path / "policy", cfg, [0.0] * 5, max_steps=9, reference_scoop_m=[ref])
    img = np.zeros((48, 48, 3), dtype=np.uint8)
    q = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    anchor = ScoopAnchor(point_m=np.array([0.15, -0.3, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), floor_z_m=-0.5)

    def run(held: list[bool]) -> list[tuple[float, bool]]:
        rt.reset(seed=0)
        rt._anchor = anchor
        out, tip = [], np.array([0.15, -0.3, 0.13, 0.0, 0.0])
        for i, hold in enumerate(held):
            a = rt.act(img, img, q, 0.1 * i, tip=tip)
            out.append((round(float(a.tip_target[2]) - 0.03, 4), a.done))
            # the spoon reached the target; held: it stays 30 mm above it
            tip = a.tip_target + np.array([0.0, 0.0, 0.03 if hold else 0.0, 0.0, 0.0])
        return out

    assert run([False] * 4) == [(0.10, False), (0.07, False), (0.04, False), (0.02, True)]
    assert rt.reference_waits == 0 and max(rt.tracking_lags_m) < 1e-6
    assert run([False, True, True, False, False, False]) == [(0.10, False), (0.07, False), (0.07, False),
                                                              (0.07, False), (0.04, False), (0.02, True)]
    assert rt.reference_waits == 2 and max(rt.tracking_lags_m) == pytest.approx(0.03, abs=1e-6)
    # held forever: 5 waits in a row (REFERENCE_WAIT_MAX_STEPS), then on, and max_steps (9) ends it
    forever = run([True] * 9)
    assert [z for z, _ in forever] == [0.10] * 6 + [0.07] * 3 and [d for _, d in forever] == [False] * 8 + [True]


def test_reference_bins_give_each_food_depth_group_its_own_median_scoop(tmp_path: Path) -> None:
    """reference_bins: the demos are split into equal-count groups by the food's depth at their
    anchor; each group's reference is its own demos' median, each step's reference is its demo's
    group's; at run time the measured depth picks the group (no food found: the middle one), and a
    split that leaves a group empty, or a checkpoint whose tables and edges disagree, is a clear error."""
    from policies.bc_train import BCData, _targets, reference_scoops
    from policies.checkpoint import CheckpointError
    from policies.data import DataError
    from policies.scene_anchor import ScoopAnchor, depth_group

    lengths = [3, 3, 3, 3]
    n = sum(lengths)
    tt = torch.zeros(n, 5)  # the deep demos dive 40 mm, the shallow ones 10 mm (anchors at the origin)
    tt[:, 2] = torch.tensor([0.0, -0.04, 0.0, 0.0, -0.041, 0.0, 0.0, -0.01, 0.0, 0.0, -0.011, 0.0])
    z = torch.zeros(n)
    hist = torch.stack([torch.arange(n), torch.arange(n)], dim=1)
    data = BCData(wrist_f=torch.zeros(n, 3), env_f=torch.zeros(n, 3), q=torch.zeros(n, 6), actions=torch.zeros(n, 6),
                  tip=tt.clone(), tip_targets=tt, anchor=torch.zeros(n, 5), level=z, t_rel=z, xy=torch.zeros(n, 2),
                  progress=z, hist=hist, demos=["a", "b", "c", "d"], lengths=lengths, scoop_point_found=[True] * 4,
                  radius=[0.06] * 4, depth=[0.06, 0.05, 0.03, 0.025])
    refs, edges = reference_scoops(data, 2)
    assert len(refs) == 2 and len(edges) == 1 and 0.03 < edges[0] < 0.05
    assert data.depth is not None and [depth_group(d, edges) for d in data.depth] == [1, 1, 0, 0]
    assert depth_group(float("nan"), edges) == 1 and depth_group(float("nan"), [0.01, 0.02]) == 1
    torch.testing.assert_close(refs[0][1, 2], torch.tensor(-0.0105))  # the shallow pair's median dive
    torch.testing.assert_close(refs[1][1, 2], torch.tensor(-0.0405))
    data.reference, data.reference_edges = refs, edges
    on = BCTrainConfig.model_validate({"model": {"action": "anchored", "reference_scoop": True, "reference_bins": 2}})
    tgt = _targets(on, data, torch.arange(n), data.anchor)
    assert float(tgt[:, 2].abs().max()) < 0.001  # each demo is within 0.5 mm of its own group's median
    one, no_edges = reference_scoops(data, 1)
    assert no_edges == [] and abs(float(one[0][1, 2]) - (-0.0255)) < 1e-6  # one group: the median of all four
    single = BCData(**{**data.__dict__, "reference": one, "reference_edges": []})
    assert float(_targets(on, single, torch.arange(n), data.anchor)[:, 2].abs().max()) > 0.014  # 15 mm off
    with pytest.raises(ValueError, match="reference_bins needs reference_scoop"):
        BCModelConfig.model_validate({"action": "anchored", "reference_bins": 2})
    flat = BCData(**{**data.__dict__, "depth": [0.02] * 4, "reference": None, "reference_edges": []})
    with pytest.raises(DataError, match="group 1 of 2 holds no training demo"):
        reference_scoops(flat, 2)

    folder = tmp_path / "policy"
    rt = _fixed_offset_runtime(folder, on, [0.0] * 5, reference_scoop_m=[r.tolist() for r in refs],
                               reference_edges_m=edges)
    img = np.zeros((48, 48, 3), dtype=np.uint8)
    q = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    dives = []
    for surface, found in ((0.066, True), (0.034, True), (0.034, False)):  # floor at 6 mm: 60 and 28 mm of food
        rt.reset(seed=0)
        rt._anchor = ScoopAnchor(point_m=np.array([0.15, -0.3, surface]), rim_gap_m=0.03, xy=(0.5, 0.5),
                                 floor_z_m=0.006, radius_m=0.0)
        rt.scoop_point_found = found
        acts = [rt.act(img, img, q, 0.1 * i, tip=np.array([0.15, -0.3, 0.1, 0.0, 0.0])) for i in range(2)]
        dives.append((rt.reference_group, acts[1].tip_target[2] - surface))
    assert [g for g, _ in dives] == [1, 0, 1]
    # no food found: the middle (deep) group's dive, held at the floor bound (10 mm over the 6 mm floor)
    np.testing.assert_allclose([d for _, d in dives], [-0.0405, -0.0105, 0.016 - 0.034], atol=1e-4)
    doc = json.loads((folder / "checkpoint.json").read_text())
    assert "reference_scoop_m" not in doc["config"] and len(doc["config"]["reference_scoops_m"]) == 2
    doc["config"]["reference_edges_m"] = []
    (folder / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="one more table than reference_edges_m"):
        load_runtime(folder)


def test_the_room_scale_fits_the_demonstrated_drag_into_the_room_ahead_of_the_anchor(tmp_path: Path) -> None:
    """room_scale: the room is the distance along the heading to the wall clearance circle; the scale
    is that room over the demos' median, never above 1 nor below ROOM_SCALE_MIN; in training each
    demo's horizontal offsets (targets and tip history) are divided by its own scale."""
    from policies.bc_train import BCData, _demo_scales, _extra, _targets
    from policies.runtime import ROOM_SCALE_MIN, room_scale
    from policies.scene_anchor import ScoopAnchor

    centre = np.array([0.15, -0.30])
    a = ScoopAnchor(point_m=np.array([0.16, -0.30, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), floor_z_m=0.006,
                    radius_m=0.05, centre_m=centre, heading_rad=0.0)
    assert a.room_ahead_m(0.02) == pytest.approx(0.02)  # 30 mm circle, 10 mm off centre along the heading
    back = ScoopAnchor(point_m=a.point_m, rim_gap_m=0.03, xy=(0.5, 0.5), radius_m=0.05, centre_m=centre,
                       heading_rad=np.pi)
    assert back.room_ahead_m(0.02) == pytest.approx(0.04)
    side = ScoopAnchor(point_m=a.point_m, rim_gap_m=0.03, xy=(0.5, 0.5), radius_m=0.05, centre_m=centre,
                       heading_rad=np.pi / 2)
    assert side.room_ahead_m(0.02) == pytest.approx(np.sqrt(0.03**2 - 0.01**2))
    outside = ScoopAnchor(point_m=np.array([0.19, -0.30, 0.03]), rim_gap_m=0.03, xy=(0.5, 0.5), radius_m=0.05,
                          centre_m=centre)
    assert outside.room_ahead_m(0.02) is None  # already within the clearance: no room to speak of
    no_bowl = ScoopAnchor(point_m=a.point_m, rim_gap_m=0.03, xy=(0.5, 0.5))
    assert no_bowl.room_ahead_m(0.02) is None
    assert room_scale(0.02, 0.035) == pytest.approx(0.02 / 0.035)
    assert room_scale(0.05, 0.035) == 1.0 and room_scale(0.005, 0.035) == ROOM_SCALE_MIN
    assert room_scale(None, 0.035) == 1.0 and room_scale(0.02, 0.0) == 1.0

    n = 4  # two demos of two steps: rooms 20 and 40 mm, median 30
    tip = torch.zeros(n, 5)
    tip[:, 0] = torch.tensor([0.01, 0.02, 0.01, 0.02])
    z = torch.zeros(n)
    data = BCData(wrist_f=torch.zeros(n, 3), env_f=torch.zeros(n, 3), q=torch.zeros(n, 6), actions=torch.zeros(n, 6),
                  tip=tip, tip_targets=tip.clone(), anchor=torch.zeros(n, 5), level=z, t_rel=z, xy=torch.zeros(n, 2),
                  progress=z, hist=torch.tensor([[0, 0], [0, 1], [2, 2], [2, 3]]), demos=["a", "b"], lengths=[2, 2],
                  scoop_point_found=[True, True], radius=[0.05, 0.05], room=[0.02, 0.04])
    data.hscale = _demo_scales(data, 0.03)
    torch.testing.assert_close(data.hscale, torch.tensor([2 / 3, 2 / 3, 1.0, 1.0]))
    cfg = BCTrainConfig.model_validate({"model": {"action": "anchored", "room_scale": True}})
    idx = torch.arange(n)
    torch.testing.assert_close(_targets(cfg, data, idx, data.anchor)[:, 0], torch.tensor([0.015, 0.03, 0.01, 0.02]))
    x = _extra(cfg, data, idx, None)
    assert x is not None
    torch.testing.assert_close(x[:, 5], torch.tensor([0.015, 0.03, 0.01, 0.02]))  # the newest tip's offset
    with pytest.raises(ValueError, match="room_scale"):
        BCModelConfig.model_validate({"action": "absolute", "room_scale": True})
    folder = tmp_path / "policy"  # at run time: the anchor's room over the demos' median
    save_policy(folder, _model(cfg), REP, cfg, ["a"], 20, [0.5, 0.5], {}, {}, train_room_m=0.03)
    from policies.runtime import WALL_CLEARANCE_M

    s = (0.05 - WALL_CLEARANCE_M - 0.01) / 0.03  # the room ahead inside the clearance, over the median
    np.testing.assert_allclose(load_runtime(folder)._scale(a), [s, s, 1.0, 1.0, 1.0])


def test_an_anchored_network_without_absolute_inputs_ignores_the_joints_and_the_scoop_point() -> None:
    """absolute_inputs: false drops the joint positions and the image-space scoop point (they place
    the scoop in the demos' bowl); only an anchored network may, and the checkpoint round-trips."""
    with pytest.raises(ValueError, match="absolute_inputs"):
        BCTrainConfig.model_validate({"model": {"absolute_inputs": False}})
    bc = BCTrainConfig.model_validate({"model": {"action": "anchored", "absolute_inputs": False}})
    m = _model(bc)
    with_abs = _model(BCTrainConfig.model_validate({"model": {"action": "anchored"}}))
    first = next(iter(m.bc.mlp.parameters()))
    assert first.shape[1] == next(iter(with_abs.bc.mlp.parameters())).shape[1] - 2 - 6 * bc.model.frames
    b, k, f = 3, bc.model.frames, m.encoder.out_dim
    wrist, env, t, extra = torch.randn(b, k, f), torch.randn(b, f), torch.rand(b), torch.randn(b, k * 5 + 1)
    a = m.bc(wrist, env, torch.rand(b, 2), torch.randn(b, k, 6), t, extra).mixture.means
    other = m.bc(wrist, env, torch.rand(b, 2), torch.randn(b, k, 6), t, extra).mixture.means
    assert torch.equal(a, other)
    moved = m.bc(wrist, env, torch.rand(b, 2), torch.randn(b, k, 6), t, extra + 1.0).mixture.means
    assert not torch.allclose(a, moved)


def test_the_scone_like_network_sees_the_frames_and_the_joints_but_no_scoop_point() -> None:
    """scoop_point_input: false (the SCONE-like baseline): the image-space scoop point is not fed,
    the joint positions still are; it needs the absolute inputs it leaves the scoop point out of."""
    with pytest.raises(ValueError, match="scoop_point_input: false needs absolute_inputs: true"):
        BCTrainConfig.model_validate({"model": {"action": "anchored", "absolute_inputs": False,
                                                "scoop_point_input": False}})
    bc = BCTrainConfig.model_validate({"model": {"action": "absolute", "scoop_point_input": False}})
    m, with_xy = _model(bc), _model(BCTrainConfig.model_validate({"model": {"action": "absolute"}}))
    first = next(iter(m.bc.mlp.parameters()))
    assert first.shape[1] == next(iter(with_xy.bc.mlp.parameters())).shape[1] - 2
    b, k, f = 3, bc.model.frames, m.encoder.out_dim
    wrist, env, q, t = torch.randn(b, k, f), torch.randn(b, f), torch.randn(b, k, 6), torch.rand(b)
    a = m.bc(wrist, env, torch.rand(b, 2), q, t).mixture.means
    assert torch.equal(a, m.bc(wrist, env, torch.rand(b, 2), q, t).mixture.means)
    assert not torch.allclose(a, m.bc(wrist, env, torch.rand(b, 2), q + 0.5, t).mixture.means)
    xy = torch.rand(b, 2)
    assert not torch.allclose(with_xy.bc(wrist, env, xy, q, t).mixture.means,
                              with_xy.bc(wrist, env, xy + 0.5, q, t).mixture.means)


def test_a_tip_pose_beyond_reach_moves_the_tip_part_of_the_way_toward_it() -> None:
    """Where the anchored target has no IK solution on the branch, the adapter tries a half, a
    quarter, an eighth of the way there (the arm still moves toward it); only then it holds."""
    from imrl_ctrl.sim.planning import tip_params

    q0 = np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5])
    tip0 = tip_params(q0)
    far = tip0 + np.array([0.0, 0.0, 0.45, 0.0, 0.0])  # beyond the UR3e's 0.5 m reach
    adapter = LearnedPolicy(None, "test")
    q = adapter._toward(far, q0)
    reached = tip_params(q)
    assert tip0[2] + 0.04 < reached[2] < far[2] - 0.1 and adapter.ik_holds == 0
    np.testing.assert_allclose(reached[[0, 1, 3, 4]], tip0[[0, 1, 3, 4]], atol=1e-6)
    nowhere = tip0 + np.array([0.0, 0.0, 1e6, 0.0, 0.0])
    assert np.array_equal(adapter._toward(nowhere, q0), q0) and adapter.ik_holds == 1


def test_the_dish_is_kept_inside_the_estimated_wall_its_back_too() -> None:
    """Below the rim the tip keeps TIP_WALL_CLEARANCE_M from the wall and the dish's front corners
    FRONT_CORNER_CLEARANCE_M (a wall scoop heads into the wall); where the dish's back is no higher
    than BACK_RIM_MARGIN_M over the rim, the whole dish moves toward the centre until its back is
    BACK_WALL_CLEARANCE_M inside (a smaller bowl than the demos': the back met the rim and the layer
    braked every plan) and, with a corner clearance (bc.model.back_corner_clearance_m), each corner
    of the back that far inside (a scoop near the wall: a corner 2.7 mm from it). Higher up nothing
    changes."""
    from policies.runtime import (
        BACK_RIM_MARGIN_M,
        BACK_WALL_CLEARANCE_M,
        DISH_LENGTH_M,
        FRONT_CORNER_CLEARANCE_M,
        TIP_WALL_CLEARANCE_M,
        keep_inside_wall,
    )
    from policies.scene_anchor import DISH_HALF_WIDTH_M, ScoopAnchor

    c = np.array([0.15, -0.30])
    anchor = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.03]), rim_gap_m=0.04, xy=(0.5, 0.5), floor_z_m=0.006,
                         radius_m=0.058, centre_m=c)
    rim_z = 0.07

    def back(t: np.ndarray) -> np.ndarray:
        return t[:2] - DISH_LENGTH_M * np.cos(t[3]) * np.array([np.cos(t[4]), np.sin(t[4])])

    inside = np.array([c[0] + 0.01, c[1], 0.05, 0.3, 0.0])  # heading +x: the back 32 mm behind the centre
    t = inside.copy()
    keep_inside_wall(t, anchor)
    np.testing.assert_array_equal(t, inside)
    near_wall = np.array([c[0] - 0.01, c[1], 0.05, 0.3, 0.0])  # the back 52.5 mm out, the wall at 58
    t = near_wall.copy()
    keep_inside_wall(t, anchor)
    assert np.linalg.norm(back(t) - c) == pytest.approx(0.058 - BACK_WALL_CLEARANCE_M, abs=1e-9)
    np.testing.assert_array_equal(t[2:], near_wall[2:])  # the height and orientation are kept
    assert t[0] > near_wall[0]  # moved toward the centre
    high = near_wall.copy()
    high[2] = rim_z + BACK_RIM_MARGIN_M + 0.001  # the back over the rim's margin: free to pass over it
    t = high.copy()
    keep_inside_wall(t, anchor)
    np.testing.assert_array_equal(t, high)
    # the tip 32 mm out, its front corners 52.7 mm and the back's centre 39 mm (inside their bounds),
    # the back's left corner 57.5 mm: at the wall
    side = np.array([c[0] + 0.015, c[1] + 0.028, 0.05, 0.3, 0.0])
    t = side.copy()
    keep_inside_wall(t, anchor)  # without a corner clearance: only the centre, already inside
    np.testing.assert_array_equal(t, side)
    keep_inside_wall(t, anchor, 0.004)
    corners = [back(t) + np.array([0.0, w]) for w in (DISH_HALF_WIDTH_M, -DISH_HALF_WIDTH_M)]
    assert max(np.linalg.norm(p - c) for p in corners) == pytest.approx(0.058 - 0.004, abs=1e-9)
    assert np.linalg.norm(t[:2] - c) < np.linalg.norm(side[:2] - c) and t[1] < side[1]  # toward the centre
    np.testing.assert_array_equal(t[2:], side[2:])
    # tipped up below the rim, heading into the wall (a wall scoop): the tip 52 mm out, 6 mm off the
    # wall, is free; its front corners 56.7 mm out are not: the tip moves in until they keep theirs
    tip_out = np.array([c[0] + 0.052, c[1], 0.05, -0.2, 0.0])
    t = tip_out.copy()
    keep_inside_wall(t, anchor)
    front = [np.linalg.norm(t[:2] + np.array([0.0, w]) - c) for w in (DISH_HALF_WIDTH_M, -DISH_HALF_WIDTH_M)]
    assert max(front) <= 0.058 - FRONT_CORNER_CLEARANCE_M + 1e-9
    # no farther in than it needs (each corner's pull moves the other's in too)
    assert max(front) > 0.058 - FRONT_CORNER_CLEARANCE_M - 0.002
    assert t[0] < tip_out[0] and np.linalg.norm(t[:2] - c) <= 0.058 - TIP_WALL_CLEARANCE_M
    np.testing.assert_array_equal(t[2:], tip_out[2:])
    across = np.array([c[0], c[1] + 0.05, 0.05, -0.2, 0.0])  # the tip 50 mm out, heading along the wall
    t = across.copy()
    keep_inside_wall(t, anchor)  # the outer front corner 72.5 mm out: the tip comes in past its own bound
    assert np.linalg.norm(t[:2] + np.array([0.0, DISH_HALF_WIDTH_M]) - c) <= 0.058 - FRONT_CORNER_CLEARANCE_M + 1e-9
    assert np.linalg.norm(t[:2] - c) < 0.058 - TIP_WALL_CLEARANCE_M - 0.01


def test_the_floor_bound_comes_down_over_thin_food_only_with_the_option() -> None:
    """floor_clearance: the constant FLOOR_CLEARANCE_M without bc.model.thin_food_submersion_m or
    where no food was found (NaN); with it, over food thinner than the bound plus the submersion,
    low enough for the dish to go that far under the surface, never under the lowest; bound_to_bowl
    holds a level dish's tip at the clearance it is given."""
    from policies.runtime import FLOOR_CLEARANCE_M, bound_to_bowl, floor_clearance
    from policies.scene_anchor import ScoopAnchor

    assert round(FLOOR_CLEARANCE_M, 6) == 0.010  # the values below are written for it
    assert floor_clearance(0.012, None, 0.007) == FLOOR_CLEARANCE_M  # off: constant
    assert floor_clearance(float("nan"), 0.006, 0.007) == FLOOR_CLEARANCE_M  # no food found: constant
    assert floor_clearance(0.030, 0.006, 0.007) == FLOOR_CLEARANCE_M  # a full bowl: as before
    assert floor_clearance(0.016, 0.006, 0.007) == pytest.approx(FLOOR_CLEARANCE_M)  # the edge
    assert floor_clearance(0.014, 0.006, 0.007) == pytest.approx(0.008)  # 6 mm under a 14 mm surface
    assert floor_clearance(0.011, 0.006, 0.007) == pytest.approx(0.007)  # held at the lowest
    assert floor_clearance(0.0, 0.006, 0.0) == pytest.approx(0.0)
    assert floor_clearance(0.002, 0.006, 0.012) == FLOOR_CLEARANCE_M  # never above the constant
    anchor = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.017]), rim_gap_m=0.05, xy=(0.5, 0.5), floor_z_m=0.006,
                         radius_m=0.058, centre_m=np.array([0.15, -0.30]))
    low = np.array([0.15, -0.30, 0.0, 0.0, 0.0])  # asks for the floor itself, the dish level
    assert bound_to_bowl(low.copy(), anchor)[2] == pytest.approx(0.006 + FLOOR_CLEARANCE_M)
    assert bound_to_bowl(low.copy(), anchor, None, 0.007)[2] == pytest.approx(0.006 + 0.007)


def test_a_learned_policy_measures_its_floor_bound_once_per_scoop_from_the_food_it_found(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With bc.model.thin_food_submersion_m the runtime sets the scoop's floor bound from the food's
    depth at the anchor it measured, bounds its tip targets by it and the run's events record it;
    where no food was found it keeps the constant bound."""
    import policies.runtime as runtime_mod
    from policies.runtime import FLOOR_CLEARANCE_M
    from policies.scene_anchor import ScoopAnchor

    bc = BCTrainConfig.model_validate({"model": {"action": "anchored", "thin_food_submersion_m": 0.006,
                                                 "thin_food_floor_m": 0.007}})
    # asks for a tip 1 m under the anchor: only the floor bound decides its height
    folder = _save_fixed_offset(tmp_path / "policy", bc, [0.0, 0.0, -1.0, 0.0, 0.0])
    policy, _ = make_policy(str(folder), 10.0, 0)
    assert isinstance(policy, LearnedPolicy)
    obs = _anchored_obs(np.array([0.7, -1.0, 1.5, 1.4, 1.0, -0.5]))
    thin = ScoopAnchor(point_m=np.array([0.15, -0.30, 0.006 + 0.012]), rim_gap_m=0.05, xy=(0.5, 0.5),
                       floor_z_m=0.006, radius_m=0.058, centre_m=np.array([0.15, -0.30]))
    calls: list[int] = []

    def measured(*args: Any, **kwargs: Any) -> tuple[ScoopAnchor, bool]:
        calls.append(1)
        return thin, True

    monkeypatch.setattr(runtime_mod, "measure_anchor", measured)
    policy.reset(seed=0)
    for t in (1.0, 1.1, 1.2):
        a = policy.runtime.act(t=t, **policy.runtime_inputs(obs))
        assert a.tip_target is not None and a.tip_target[2] == pytest.approx(0.006 + 0.007, abs=1e-5)  # 12 mm of food
    assert len(calls) == 1 and policy.runtime.floor_clearance_m == pytest.approx(0.007)
    assert policy.plan_info["floor_clearance_m"] == pytest.approx(0.007)
    monkeypatch.setattr(runtime_mod, "measure_anchor", lambda *a, **k: (thin, False))  # no food: the fallback
    policy.reset(seed=0)
    a = policy.runtime.act(t=1.0, **policy.runtime_inputs(obs))
    assert policy.runtime.floor_clearance_m == FLOOR_CLEARANCE_M
    assert a.tip_target is not None and a.tip_target[2] == pytest.approx(0.006 + FLOOR_CLEARANCE_M, abs=1e-5)
    with pytest.raises(ValueError, match=r"thin_food_submersion_m: 0\.006 needs action: anchored"):
        BCModelConfig.model_validate({"thin_food_submersion_m": 0.006})


def _adapter_on(anchor: Any) -> LearnedPolicy:
    """The learned policy's adapter over a stand-in runtime whose only state is this scoop's anchor
    (what the handle bound and the stall rule read)."""

    class Runtime:
        def __init__(self) -> None:
            self.anchor = anchor

        def reset(self, *, seed: int | None = None) -> None:
            pass

    return LearnedPolicy(Runtime(), "test")


def test_the_handle_bound_tips_the_dish_down_until_the_bowl_itself_has_room_for_the_handle() -> None:
    """Where the handle would pass the rim too low (Quickstart seed 4's third scoop: the layer braked
    every plan until the timeout), the adapter tips the dish further down on the bowl as perceived
    (round, centre, radius, rim height); judged here on the real bowl's mesh geometry, not on that
    estimate. A pose whose handle is clear is left alone; the extra pitch is released gently."""
    from imrl_ctrl.config import load_bowl
    from imrl_ctrl.policy_factory import HANDLE_CLEARANCE_M, HANDLE_PITCH_RELEASE_RAD, handle_safe_pitch
    from imrl_ctrl.sim.bowls import make_bowl
    from imrl_ctrl.sim.planning import heading, spoon_clearance, tip_pose
    from policies.scene_anchor import ScoopAnchor

    bowl = make_bowl(load_bowl("white_circular"))
    origin = np.array([0.3, -0.1, 0.0])
    centre, radius, rim = origin[:2], bowl.config.inner_diameter_m / 2, bowl.rim_height_m

    def handle_clear(t: np.ndarray) -> float:
        return spoon_clearance(tip_pose(t[:3], heading(float(t[4])), float(t[3])), bowl, origin, "handle")

    tipped = 0
    for dx in (-0.01, 0.0, 0.01):
        for z in (0.035, 0.05):
            for pitch in (0.0, 0.2):
                for yaw in (0.0, 0.7, -2.0):
                    tip = np.array([centre[0] + dx * np.cos(yaw), centre[1] + dx * np.sin(yaw), z, pitch, yaw])
                    safe = tip.copy()
                    safe[3] = handle_safe_pitch(tip, centre, radius, rim)
                    if handle_clear(tip) >= HANDLE_CLEARANCE_M:
                        assert safe[3] == tip[3], tip  # clear already: unchanged
                        continue
                    tipped += 1
                    assert safe[3] > tip[3] and handle_clear(safe) >= HANDLE_CLEARANCE_M - 0.001, (tip, safe)
    assert tipped >= 10, "the poses tried must bring the handle to the rim"

    anchor = ScoopAnchor(point_m=np.array([*centre, 0.04]), rim_gap_m=rim - 0.04, xy=(0.5, 0.5), floor_z_m=0.006,
                         radius_m=radius, centre_m=centre)

    adapter = _adapter_on(anchor)
    low = np.array([centre[0] - 0.01, centre[1], 0.035, 0.2, 0.0])  # the handle 14 mm into the rim
    first = adapter._handle_bound(low)
    assert first[3] > low[3] and adapter.handle_pitch_max_deg > 0.0
    free = np.array([centre[0] + 0.01, centre[1], 0.06, 0.2, 0.0])  # needs nothing: released one step
    second = adapter._handle_bound(free)
    assert second[3] == pytest.approx(free[3] + first[3] - low[3] - HANDLE_PITCH_RELEASE_RAD)
    adapter.reset()
    assert adapter._handle_bound(free)[3] == free[3] and adapter.handle_pitch_max_deg == 0.0


def test_the_stall_rule_goes_across_first_where_the_tip_stalls_near_the_rim_with_its_target_below() -> None:
    """Seen water, validation seed 1505920000: the dish stalled at the rim height (the layer braked
    every plan: its back would have come down onto the rim) while the network asked again and again
    for a target 20 mm lower and 21 mm further in. The adapter then holds the target at the tip's
    height until the tip is across; elsewhere it leaves the network's target alone."""
    from imrl_ctrl.policy_factory import STALL_GAP_M, STALL_STEPS
    from policies.scene_anchor import ScoopAnchor

    centre = np.array([0.15, -0.30])
    anchor = ScoopAnchor(point_m=np.array([0.16, -0.29, 0.04]), rim_gap_m=0.028, xy=(0.5, 0.5), floor_z_m=0.006,
                         radius_m=0.058, centre_m=centre)  # rim at 0.068

    adapter = _adapter_on(anchor)
    stuck = np.array([0.156, -0.266, 0.060])
    wanted = np.array([0.155, -0.288, 0.040, 0.40, -0.30])
    for i in range(STALL_STEPS):
        adapter._tips.append(stuck + np.array([0.0, 0.0, 1e-4 * i]))
        out = adapter._stall_rule(wanted)
        if i < STALL_STEPS - 1:
            assert np.array_equal(out, wanted)  # not yet stalled for long enough
    assert out[2] == pytest.approx(stuck[2] + 1e-4 * (STALL_STEPS - 1)) and np.array_equal(out[[0, 1, 3, 4]],
                                                                                            wanted[[0, 1, 3, 4]])
    adapter._tips.append(np.array([0.155, -0.280, 0.060]))  # moving across: still held, though no longer stalled
    assert adapter._stall_rule(wanted)[2] > wanted[2] and adapter.stall_holds == 2
    adapter._tips.append(np.array([0.155, -0.288 + STALL_GAP_M / 2, 0.060]))  # across: the target goes down
    assert np.array_equal(adapter._stall_rule(wanted), wanted)

    for tips, target in (
        ([stuck] * STALL_STEPS, np.array([*stuck[:2] + 0.002, 0.040, 0.4, -0.3])),  # straight below: no hold
        ([stuck] * STALL_STEPS, np.array([*wanted[:2], 0.058, 0.4, -0.3])),  # barely lower: no hold
        ([stuck + np.array([0.0, 0.0, 0.04])] * STALL_STEPS, wanted),  # 32 mm over the rim (the path in): no hold
        ([stuck + np.array([0.002 * i, 0.0, 0.0]) for i in range(STALL_STEPS)], wanted),  # moving: no hold
    ):
        adapter.reset()
        adapter._tips.extend(tips)
        assert np.array_equal(adapter._stall_rule(target), target), (tips, target)
    assert adapter.stall_holds == 0
