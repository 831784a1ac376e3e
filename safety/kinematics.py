"""Forward kinematics of the robot (arm + spoon) for the safety layer, from its own MJCF.

The safety layer loads the robot model on its own (``Kinematics.from_xml``) and keeps its own
``MjData``: it never reads the simulator's state, so the same code runs in front of a real UR.

Conventions: the model's first six joints are the UR joints in controller order, and the model's
world frame is the UR base frame. The spoon's *level axis* is the dish's opening normal (the
"spoon up" direction): the spoon is level when that axis points along world +z, and its tilt is
the angle between the two.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: the frames the safety layer reads in the robot MJCF (imrl_ctrl/assets/ur3e.xml)
TIP_SITE = "spoon_tip"
LEVEL_BODY = "spoon_dish"
LEVEL_AXIS_LOCAL = (1.0, 0.0, 0.0)  # the dish's opening normal in the spoon_dish body frame


class Kinematics:
    """FK on a private ``MjData``: ``forward(q)`` then read ``tip_position``, ``level_axis``, ``tilt_rad``."""

    def __init__(
        self,
        model: mujoco.MjModel,
        tip_site: str = TIP_SITE,
        level_body: str = LEVEL_BODY,
        level_axis_local: tuple[float, float, float] = LEVEL_AXIS_LOCAL,
    ) -> None:
        if model.nq < 6:
            raise ValueError(f"the robot model has {model.nq} joint coordinates, expected at least 6")
        self.model = model
        self.data = mujoco.MjData(model)
        self.tip_site_id = _named(model, mujoco.mjtObj.mjOBJ_SITE, tip_site)
        self.level_body_id = _named(model, mujoco.mjtObj.mjOBJ_BODY, level_body)
        a = np.asarray(level_axis_local, dtype=np.float64)
        self.level_axis_local = a / np.linalg.norm(a)

    @staticmethod
    def from_xml(path: str | Path) -> Kinematics:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"robot model {p} does not exist: give the path of the robot's MJCF")
        return Kinematics(mujoco.MjModel.from_xml_path(str(p)))

    def forward(self, q: FloatArray) -> None:
        """Set the six joint angles q (6,) [rad] and update every body, geom and site pose."""
        self.data.qpos[:6] = q
        mujoco.mj_kinematics(self.model, self.data)

    def tip_position(self) -> FloatArray:
        """World position (3,) [m] of the spoon tip after the last ``forward``."""
        return self.data.site_xpos[self.tip_site_id].copy()

    def level_axis(self) -> FloatArray:
        """World direction (3,) of the dish's opening normal after the last ``forward``."""
        R = self.data.xmat[self.level_body_id].reshape(3, 3)
        return R @ self.level_axis_local

    def tilt_rad(self) -> float:
        """Angle [rad] between the dish's opening normal and world +z (0 = level)."""
        return float(np.arccos(np.clip(self.level_axis()[2], -1.0, 1.0)))


def _named(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ValueError(f"the robot model has no {kind.name[6:].lower()} named {name!r}")
    return int(i)
