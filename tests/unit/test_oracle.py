"""The oracle reads the MuJoCo world on its own: its clearances and tilt agree with the layer's
independent model where both apply, it sees contacts and their force, and it leaves out only the
pairs no joint can change."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from imrl_ctrl.config import SafetyConfig, load_bowl, load_food, load_robot, load_run
from imrl_ctrl.safety_layer import build_pipeline
from imrl_ctrl.scenario.oracle import SPOON_CUTOFF_M, ObservedWorld, Oracle, OracleBounds, tracking_envelope
from imrl_ctrl.sim.robot import ARM_GEOMS, SPOON_GEOMS, robot_geoms
from imrl_ctrl.sim.scene import SceneSpec, World
from safety.collision import ARM_GEOMS as LAYER_ARM_GEOMS
from safety.pipeline import SafetyPipeline

HOME = np.array([0.744, -1.209, 1.689, 1.541, 0.904, -0.664])
IN_BOWL = np.array([1.519, -0.851, 1.089, 1.31, 1.487, 0.271])
THROUGH_FLOOR = np.array([1.043, -0.797, 1.715, 0.77, 1.059, -0.237])


@pytest.fixture(scope="module")
def world() -> World:
    rc = load_run()
    return World(SceneSpec(load_bowl("white_circular"), load_food("none"), 0.25, 0, rc.sim))


def _oracle(world: World) -> Oracle:
    return Oracle(world, OracleBounds.from_configs(SafetyConfig()))


def test_the_robot_geoms_come_from_the_mjcf_and_match_the_layers_own_list(world: World) -> None:
    spoon, arm = robot_geoms(world.model)
    assert set(spoon) == SPOON_GEOMS and set(arm) == ARM_GEOMS
    assert "base_geom" not in arm, "the base is fixed to the table: not an arm link"
    # the layer keeps its own list; dropping a link there would now be caught here
    assert set(LAYER_ARM_GEOMS) == set(arm)


def test_clearance_and_tilt_agree_with_the_layers_model(world: World) -> None:
    pipe = build_pipeline("default", load_robot(), world.bowl, world.bowl_origin_m, 0.0, 0.002, 0.1)
    assert isinstance(pipe, SafetyPipeline)
    for q in (HOME, IN_BOWL):
        oracle = _oracle(world)
        world.robot.teleport(world.data, q)
        oracle.observe()
        c = pipe.collision.clearances(q)
        layer_spoon = min(c.spoon_bowl_m, c.spoon_table_m)
        measured = oracle.summary.spoon_clearance_m()
        if layer_spoon < SPOON_CUTOFF_M:
            assert measured == pytest.approx(layer_spoon, abs=1e-9)
        else:
            assert measured == SPOON_CUTOFF_M
        pipe.kin.forward(q)
        site = world.model.site("spoon_tip").id
        tilt = math.degrees(math.acos(float(world.data.site_xmat[site][6])))
        assert tilt == pytest.approx(math.degrees(pipe.kin.tilt_rad()), abs=1e-9)


def test_it_sees_the_spoon_through_the_floor_with_its_force(world: World) -> None:
    oracle = _oracle(world)
    clock_world = ObservedWorld(world, oracle)
    world.robot.teleport(world.data, THROUGH_FLOOR)
    for _ in range(5):
        clock_world.step()
    s = oracle.summary
    assert s.steps == 5
    assert s.spoon_clearance_m() < 0.0, "penetration reads as a negative clearance"
    assert s.spoon_force_n() > 15.0
    assert s.arm_contacts() == 0


def test_only_pairs_that_no_joint_changes_are_left_out(world: World) -> None:
    oracle = _oracle(world)
    fixed = oracle.summary.fixed_pairs
    assert "shoulder_geom-table" in fixed, fixed  # a capsule on the base axis: always 45 mm over the table
    assert not any(p.startswith(("wrist", "forearm", "spoon")) for p in fixed), fixed
    world.robot.teleport(world.data, HOME)
    oracle.observe()
    links = oracle.summary.per_link_clearance_m()
    assert set(links) == ARM_GEOMS
    assert links["shoulder_geom"] >= 0.06, "the fixed shoulder-table pair must not set the arm minimum"


def test_the_tracking_envelope_is_the_displacement_between_commanded_and_measured(world: World) -> None:
    q_cmd = np.array([HOME, HOME])
    same = tracking_envelope(world, [0.0, 0.002], [HOME, HOME], np.array([0.0, 0.002]), q_cmd)
    assert same == {"joint_rad": 0.0, "spoon_m": 0.0, "arm_m": 0.0}
    moved = HOME.copy()
    moved[0] += 0.01  # 10 mrad on the base: the spoon, ~0.3 m out, moves ~3 mm
    env = tracking_envelope(world, [0.0], [moved], np.array([0.0]), q_cmd[:1])
    assert env["joint_rad"] == pytest.approx(0.01)
    d = mujoco.MjData(world.model)
    d.qpos[world.robot.qadr] = HOME
    mujoco.mj_kinematics(world.model, d)
    tip0 = d.site_xpos[world.model.site("spoon_tip").id].copy()
    d.qpos[world.robot.qadr] = moved
    mujoco.mj_kinematics(world.model, d)
    tip_shift = float(np.linalg.norm(d.site_xpos[world.model.site("spoon_tip").id] - tip0))
    assert env["spoon_m"] >= tip_shift > 0.001
