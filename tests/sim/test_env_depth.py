"""The simulated RGB-D environment camera: its depth and calibration measure the real scene."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.backends.mujoco import SimObserver
from imrl_ctrl.config import load_bowl, load_food, load_run
from imrl_ctrl.sim.scene import SceneSpec, World
from policies.scene_anchor import backproject, scoop_anchor
from policies.segmentation import ClassicalSegmenter


@pytest.mark.parametrize("bowl", ["white_circular", "green_square"])
def test_the_anchor_measured_by_the_camera_is_on_the_simulated_food(bowl: str) -> None:
    rc = load_run()
    world = World(SceneSpec(load_bowl(bowl), load_food("cereal"), 0.5, 0, rc.sim))
    obs = SimObserver(world, frames=True, size=128)
    f = obs.observe(obs.capture()).frames
    assert f is not None and f.env_depth is not None and f.env_camera is not None
    assert f.env_depth.shape == (128, 128)
    pts = backproject(f.env_depth, f.env_camera.K, f.env_camera.T_base_cam)
    # most of the view is table top: its height comes back to within a millimetre
    assert np.median(pts[..., 2]) == pytest.approx(rc.sim.table_height_m, abs=1e-3)
    a = scoop_anchor(f.env, f.env_depth, f.env_camera.K, f.env_camera.T_base_cam, ClassicalSegmenter())
    assert a is not None
    part = world.particle_positions()
    top = float(np.max(part[:, 2] + world.particles.radii_m))
    assert part[:, 2].min() < a.point_m[2] <= top + 1e-3, "the anchor lies on the food, not the bowl or the table"
    inner = world.bowl.config.inner_diameter_m / 2
    assert np.linalg.norm(a.point_m[:2] - world.bowl_origin_m[:2]) < inner, "inside the bowl"
    rim = world.bowl_origin_m[2] + world.bowl.rim_height_m
    assert a.point_m[2] + a.rim_gap_m == pytest.approx(rim, abs=4e-3), "the rim's height, from the camera"
