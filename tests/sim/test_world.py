"""The physical scene: food stays in the bowl, eaten food leaves the world, contacts are physical."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.config import SimConfig, load_bowl, load_food, load_robot
from imrl_ctrl.episode import home_q
from imrl_ctrl.sim.metrics import in_bowl
from imrl_ctrl.sim.scene import PARK_Z_M, SceneSpec, World

pytestmark = pytest.mark.sim


@pytest.mark.parametrize(
    ("bowl", "food"),
    [("white_circular", "cereal"), ("small_blue_circular", "water"), ("transparent_square", "soup")],
)
def test_settled_food_stays_in_the_bowl(bowl: str, food: str) -> None:
    w = World(SceneSpec(load_bowl(bowl), load_food(food), 0.4, 0, SimConfig()))
    w.robot.teleport(w.data, home_q(w, load_robot()))
    top0 = w.particle_positions()[:, 2].max()
    w.settle(0.5)
    pos = w.particle_positions()
    assert in_bowl(pos, w.particles.radii_m, w.bowl, w.bowl_origin_m).all()
    local = pos - w.bowl_origin_m
    # resting inside the cavity: above the inner bottom, below the rim, slow
    assert (local[:, 2] > w.bowl.inner_bottom_z_m).all()
    assert pos[:, 2].max() <= top0 + 1e-3
    assert np.linalg.norm(w.particle_velocities(), axis=1).max() < 0.2
    assert not w.contact_log.arm_contact


def test_removed_particles_leave_every_contact() -> None:
    w = World(SceneSpec(load_bowl("white_circular"), load_food("cereal"), 0.3, 1, SimConfig()))
    w.robot.teleport(w.data, home_q(w, load_robot()))
    w.settle(0.2)
    gone = np.zeros(w.particle_count, dtype=bool)
    gone[:10] = True
    assert w.remove_particles(gone) == 10
    assert w.remove_particles(gone) == 0  # already gone
    w.settle(0.3)
    pos = w.particle_positions()
    np.testing.assert_allclose(pos[:10, 2], PARK_Z_M, atol=1e-6)  # parked, not falling
    assert w.active.sum() == w.particle_count - 10


def test_same_seed_same_scene_other_seed_other_scene() -> None:
    a = World(SceneSpec(load_bowl("white_circular"), load_food("rice"), 0.3, 5, SimConfig()))
    b = World(SceneSpec(load_bowl("white_circular"), load_food("rice"), 0.3, 5, SimConfig()))
    c = World(SceneSpec(load_bowl("white_circular"), load_food("rice"), 0.3, 6, SimConfig()))
    np.testing.assert_array_equal(a.particle_positions(), b.particle_positions())
    assert not np.array_equal(a.particle_positions(), c.particle_positions())
