"""safety.collision: FCL clearances against MuJoCo's own geometry, the fast check against the exact
clearances, the reasons it gives, the joint-space sweep bound, and bad input.

Tolerances (metres):

* ``MJ_TOL_M = 1e-4``: FCL's mesh and MuJoCo's boxes are the same solid (tests/unit/test_bowls.py), so
  the distances agree to the distance solvers' accuracy when not in contact.
* ``CHECK_TOL_M = 1e-5``: ``check`` decides with inflated shapes and, near the margin, one exact distance;
  it may differ from ``clearances`` only by the collision and distance solvers' tolerances.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest

from imrl_ctrl.config import load_bowl, load_food, load_robot, load_run
from imrl_ctrl.episode import home_q
from imrl_ctrl.sim.planning import heading, tip_pose
from imrl_ctrl.sim.robot import ARM_GEOMS as SIM_ARM_GEOMS
from imrl_ctrl.sim.robot import SPOON_GEOMS, T_TOOL0_TIP, IKError, ik_closest
from imrl_ctrl.sim.scene import SceneSpec, World
from safety.collision import ARM_GEOMS, LEVEL_STEP_M, CollisionModel
from safety.kinematics import Kinematics

ROBOT_XML = "imrl_ctrl/assets/ur3e.xml"
SPOON_MARGIN_M = 0.002
ARM_MARGIN_M = 0.02
MJ_TOL_M = 1e-4
CHECK_TOL_M = 1e-5


@functools.cache
def _world() -> World:
    return World(SceneSpec(load_bowl("white_circular"), load_food("cereal"), 0.25, 0, load_run().sim))


def _model(**kw: object) -> CollisionModel:
    w = _world()
    args: dict[str, object] = {
        "bowl_vertices_m": w.bowl.vertices_m + w.bowl_origin_m,
        "bowl_triangles": w.bowl.triangles,
        "table_height_m": load_run().sim.table_height_m,
        "spoon_margin_m": SPOON_MARGIN_M,
        "arm_margin_m": ARM_MARGIN_M,
    }
    args.update(kw)
    return CollisionModel(Kinematics.from_xml(ROBOT_XML), **args)  # type: ignore[arg-type]


def _home() -> np.ndarray:
    return home_q(_world(), load_robot())


def _tip_q(p_bowl_m: np.ndarray, yaw_offset_rad: float, pitch_rad: float) -> np.ndarray:
    """Joint angles putting the spoon tip at p (bowl frame), heading yaw_offset from the bowl's bearing."""
    w = _world()
    o = w.bowl_origin_m
    u = heading(np.arctan2(o[1], o[0]) + yaw_offset_rad)
    return ik_closest(tip_pose(o + p_bowl_m, u, pitch_rad), T_TOOL0_TIP, _home(), max_step_rad=2.0)


@functools.cache
def _near_bowl_qs(n: int = 40, seed: int = 0) -> tuple[np.ndarray, ...]:
    """Configurations with the spoon tip in or just above the bowl, many touching it."""
    w, rng = _world(), np.random.default_rng(seed)
    b = w.bowl
    qs: list[np.ndarray] = []
    while len(qs) < n:
        r, a = rng.uniform(0.0, 0.07), rng.uniform(0.0, 2.0 * np.pi)
        p = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(b.inner_bottom_z_m, b.rim_height_m + 0.02)])
        try:
            qs.append(_tip_q(p, rng.uniform(-0.6, 0.6), np.deg2rad(rng.uniform(-10.0, 40.0))))
        except IKError:
            continue
    return tuple(qs)


def test_default_geoms_are_the_sims() -> None:
    cm = _model()
    assert set(ARM_GEOMS) == set(SIM_ARM_GEOMS)
    assert set(cm.names) == set(SIM_ARM_GEOMS) | set(SPOON_GEOMS)


def test_clearances_match_mujoco_geometry() -> None:
    """spoon-bowl, arm-bowl and spoon-table clearances equal mj_geomDistance in the sim world."""
    w, cm = _world(), _model()
    m, d = w.model, mujoco.MjData(w.model)
    bowl_g = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("bowl").id]
    spoon_g = [m.geom(n).id for n in SPOON_GEOMS]
    arm_g = [m.geom(n).id for n in SIM_ARM_GEOMS]
    table_g = m.geom("table").id
    fromto = np.zeros(6)

    def mj_min(a: list[int], b: list[int]) -> float:
        return min(mujoco.mj_geomDistance(m, d, g1, g2, 1.0, fromto) for g1 in a for g2 in b)

    compared = 0
    for q in (*_near_bowl_qs(), _home()):
        c = cm.clearances(q)
        w.robot.teleport(d, q)
        mujoco.mj_forward(m, d)
        mj_spoon = mj_min(spoon_g, bowl_g)
        if mj_spoon > 5e-4:
            assert c.spoon_bowl_m == pytest.approx(mj_spoon, abs=MJ_TOL_M)
            compared += 1
        elif mj_spoon < -5e-4:
            assert c.spoon_bowl_m == 0.0
        assert c.arm_bowl_m == pytest.approx(max(mj_min(arm_g, bowl_g), 0.0), abs=MJ_TOL_M)
        assert c.spoon_table_m == pytest.approx(max(mj_min(spoon_g, [table_g]), 0.0), abs=MJ_TOL_M)
    assert compared >= 15, "too few clear configurations to compare: widen the sampled poses"


def test_check_agrees_with_clearances() -> None:
    """None iff every clearance reaches its margin; a clearance below the margin is always reported."""
    cm = _model()
    rng = np.random.default_rng(1)
    is_spoon = np.array([n in SPOON_GEOMS for n in cm.names])
    base = np.where(is_spoon, SPOON_MARGIN_M, ARM_MARGIN_M)
    near_margin = 0
    for q0 in _near_bowl_qs():
        for _ in range(3):
            q = q0 + rng.normal(0.0, 0.03, 6)
            bowl, table = cm.geom_clearances(q)
            for extra in (0.0, 0.0003, 0.0025, 0.01):
                slack = float(np.min(np.minimum(bowl, table) - base - extra))
                near_margin += abs(slack) < 0.002
                reason = cm.check(q, extra)
                if slack < -CHECK_TOL_M:
                    assert reason is not None, f"clearance {slack:+.5f} m below the margin was not reported"
                if slack > CHECK_TOL_M:
                    assert reason is None, f"reported {reason!r} with every clearance {slack:.5f} m above its margin"
    assert near_margin >= 20, f"only {near_margin} cases near the margin: the test does not probe the boundary"


def test_extra_margin_levels() -> None:
    """Extra margins between levels use the exact margin, not the rounded one; too large raises."""
    cm = _model()
    is_spoon = np.array([n in SPOON_GEOMS for n in cm.names])
    base = np.where(is_spoon, SPOON_MARGIN_M, ARM_MARGIN_M)
    probed = 0
    for q in _near_bowl_qs():
        bowl, table = cm.geom_clearances(q)
        slack = float(np.min(np.minimum(bowl, table) - base))
        if 0.001 < slack < cm.max_extra_margin_m - LEVEL_STEP_M:
            probed += 1
            assert cm.check(q, slack - 0.3 * LEVEL_STEP_M) is None  # the level above would reject it
            assert cm.check(q, slack + 0.3 * LEVEL_STEP_M) is not None  # the level below would pass it
    assert probed >= 5
    with pytest.raises(ValueError, match="max_extra_margin_m"):
        cm.check(_home(), 0.05)
    with pytest.raises(ValueError, match="extra_margin_m"):
        cm.check(_home(), -0.001)


def test_home_is_clear() -> None:
    cm = _model()
    assert cm.check(_home()) is None
    c = cm.clearances(_home())
    assert c.spoon_bowl_m > 0.05
    assert min(c.spoon_bowl_m, c.spoon_table_m) >= SPOON_MARGIN_M
    assert min(c.arm_bowl_m, c.arm_table_m) >= ARM_MARGIN_M


def test_spoon_in_the_bowl_wall_is_reported() -> None:
    b = _world().bowl
    r = b.inner_apothem_m + 0.5 * b.config.wall_thickness_m
    for a in np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False):  # the first reachable point of the wall
        try:
            q = _tip_q(np.array([r * np.cos(a), r * np.sin(a), 0.5 * b.rim_height_m]), 0.0, np.deg2rad(10.0))
            break
        except IKError:
            continue
    else:
        pytest.fail("no point of the bowl wall is reachable")
    cm = _model()
    reason = cm.check(q)
    assert reason is not None and "bowl" in reason
    assert reason.split()[0] in SPOON_GEOMS
    assert cm.clearances(q).spoon_bowl_m == 0.0


def test_spoon_below_the_table_is_reported() -> None:
    b = _world().bowl
    q = _tip_q(np.array([0.0, -(b.outer_apothem_m + 0.06), -0.01]), 0.0, np.deg2rad(20.0))
    cm = _model()
    reason = cm.check(q)
    assert reason is not None and "table" in reason and reason.split()[0] in SPOON_GEOMS
    assert cm.clearances(q).spoon_table_m == 0.0


def test_arm_link_through_the_bowl_is_reported() -> None:
    """Move the bowl so that its floor slab cuts the forearm at home."""
    w = _world()
    kin = Kinematics.from_xml(ROBOT_XML)
    kin.forward(_home())
    c = kin.data.geom_xpos[kin.model.geom("forearm_geom").id]
    origin = c - np.array([0.0, 0.0, 0.5 * w.bowl.config.wall_thickness_m])
    cm = CollisionModel(kin, w.bowl.vertices_m + origin, w.bowl.triangles, 0.0, SPOON_MARGIN_M, ARM_MARGIN_M)
    reason = cm.check(_home())
    assert reason is not None and "bowl" in reason and reason.split()[0] in SIM_ARM_GEOMS
    bowl, _ = cm.geom_clearances(_home())
    assert bowl[cm.names.index("forearm_geom")] == 0.0
    assert cm.clearances(_home()).closest.endswith("-bowl")


def _box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],
        dtype=np.int32,
    )  # fmt: skip
    return v, f


def test_spoon_wholly_inside_the_solid_is_reported() -> None:
    """The BVH is a surface: a spoon buried in the solid touches no triangle and must still count."""
    kin = Kinematics.from_xml(ROBOT_XML)
    q = _home()
    kin.forward(q)
    spoon = [g for g in range(kin.model.ngeom) if kin.model.geom(g).name in SPOON_GEOMS]
    c = kin.data.geom_xpos[spoon]
    v, f = _box_mesh(c.min(axis=0) - 0.08, c.max(axis=0) + 0.08)
    cm = CollisionModel(kin, v, f, -1.0, SPOON_MARGIN_M, ARM_MARGIN_M, arm_geoms=())
    reason = cm.check(q)
    assert reason is not None and reason.endswith("inside the bowl solid")
    assert cm.clearances(q).spoon_bowl_m == 0.0
    far = CollisionModel(kin, v + np.array([0.0, 0.0, 1.0]), f, -1.0, SPOON_MARGIN_M, ARM_MARGIN_M, arm_geoms=())
    assert far.check(q) is None


def _shape_points(cm: CollisionModel, kin: Kinematics, margins_m: np.ndarray) -> np.ndarray:
    """(G * 8, 3) corners of each geom's box hull grown by its margin (G,), in world, after kin.forward."""
    out = []
    s = np.array([1.0, -1.0])
    signs = np.array([[a, b, c] for a in s for b in s for c in s])
    for name, m in zip(cm.names, margins_m, strict=True):
        g = kin.model.geom(name).id
        size = kin.model.geom_size[g]
        t = kin.model.geom_type[g]
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            half = size + m
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            half = np.array([size[0], size[0], size[1] + size[0]]) + m
        else:
            half = np.array([size[0], size[0], size[1]]) + m
        R = kin.data.geom_xmat[g].reshape(3, 3)
        out.append(kin.data.geom_xpos[g] + (signs * half) @ R.T)
    return np.concatenate(out)


def test_sweep_bound_holds_and_is_not_loose() -> None:
    cm, kin = _model(), Kinematics.from_xml(ROBOT_XML)
    is_spoon = np.array([n in SPOON_GEOMS for n in cm.names])
    m = np.where(is_spoon, SPOON_MARGIN_M, ARM_MARGIN_M) + cm.max_extra_margin_m  # the largest level
    rng = np.random.default_rng(2)
    ratios = []
    for _ in range(150):
        qa = _home() + rng.uniform(-1.5, 1.5, 6)
        qb = qa + rng.uniform(-0.05, 0.05, 6)
        kin.forward(qa)
        pa = _shape_points(cm, kin, m)
        moved = 0.0
        for t in np.linspace(0.0, 1.0, 6)[1:]:
            qt = qa + t * (qb - qa)
            kin.forward(qt)
            d = float(np.linalg.norm(_shape_points(cm, kin, m) - pa, axis=1).max())
            assert d <= cm.sweep_bound_m(qa, qt) + 1e-12
            moved = max(moved, d)
        ratios.append(cm.sweep_bound_m(qa, qb) / moved)
    print(f"sweep bound / largest motion: median {np.median(ratios):.2f}, max {np.max(ratios):.2f}")
    assert np.all(cm.lipschitz_m_per_rad > 0.0)
    assert float(np.median(ratios)) < 5.0, f"sweep bound {np.median(ratios):.1f}x the motion: too loose"


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"bowl_vertices_m": np.zeros((10, 2))}, "bowl_vertices_m must be"),
        ({"bowl_vertices_m": np.full((10, 3), np.nan)}, "bowl_vertices_m must be"),
        ({"bowl_triangles": np.zeros((10, 4), dtype=np.int32)}, "bowl_triangles must be"),
        ({"bowl_triangles": np.zeros((10, 3))}, "integer vertex indices"),
        ({"bowl_triangles": np.full((10, 3), 100_000, dtype=np.int32)}, "vertices"),
        ({"spoon_margin_m": -0.001}, "spoon_margin_m must be"),
        ({"arm_margin_m": -0.001}, "arm_margin_m must be"),
        ({"table_height_m": float("nan")}, "table_height_m"),
        ({"spoon_bodies": ("no_such_body",)}, "no body named"),
        ({"arm_geoms": ("no_such_geom",)}, "no geom named"),
    ],
)
def test_bad_input_raises(kw: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _model(**kw)


def test_bad_q_raises() -> None:
    cm = _model()
    with pytest.raises(ValueError, match="6 joint angles"):
        cm.check(np.zeros(5))
    with pytest.raises(ValueError, match="6 joint angles"):
        cm.sweep_bound_m(np.zeros(6), np.zeros(7))
