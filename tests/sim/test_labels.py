"""Ground-truth fullness of a scene: grows with the food, drops where a scoop leaves a hole."""

from __future__ import annotations

import numpy as np
import pytest

from imrl_ctrl.config import SimConfig, load_bowl, load_food
from imrl_ctrl.sim.labels import scene_labels
from imrl_ctrl.sim.scene import SceneSpec, World

pytestmark = pytest.mark.sim


def _world(fill: float) -> World:
    w = World(SceneSpec(load_bowl("white_circular"), load_food("rice"), fill, 0, SimConfig()))
    w.settle(0.3)
    return w


def test_fullness_grows_with_the_food_and_drops_with_a_hole() -> None:
    worlds = [_world(f) for f in (0.2, 0.5, 0.8)]
    labels = [scene_labels(w) for w in worlds]
    full = [lab.fullness for lab in labels]
    assert all(0.0 < f < 1.0 for f in full)
    assert full[0] < full[1] < full[2]
    assert [lab.particles for lab in labels] == sorted(lab.particles for lab in labels)
    w = worlds[1]
    pos = w.particle_positions() - w.bowl_origin_m
    hole = np.linalg.norm(pos[:, :2] - [0.02, 0.0], axis=1) < 0.02  # a scoop's worth from one side
    w.remove_particles(hole)
    after = scene_labels(w)
    assert after.fullness < full[1]
    assert after.particles == labels[1].particles - int(hole.sum())
    # food carried in the spoon above the rim does not count: lift every particle over the rim
    w.data.qpos[w.particle_qpos_index[2::3]] += w.bowl.rim_height_m + 0.05
    assert scene_labels(w).fullness == 0.0
