"""The camera pair a learned policy's frames come from on a robot (logic, with scripted sources)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from imrl_ctrl.camera import CameraError, CameraFrame, CameraPair


class Scripted:
    """A camera whose frames are numbered images, ``lag_s`` old when grabbed."""

    def __init__(self, name: str, lag_s: float = 0.0) -> None:
        self.name, self.lag_s, self.n, self.closed = name, lag_s, 0, False

    def grab(self) -> CameraFrame:
        self.n += 1
        return CameraFrame(time.monotonic() - self.lag_s, np.full((4, 4, 3), self.n, dtype=np.uint8))

    def close(self) -> None:
        self.closed = True


def test_the_last_k_wrist_frames_oldest_first_and_the_newest_env_frame() -> None:
    wrist, env = Scripted("wrist"), Scripted("env")
    pair = CameraPair(wrist, env, k=3)
    first = pair.frames(0.0)
    assert first.wrist.shape == (3, 4, 4, 3) and (first.wrist[:, 0, 0, 0] == 1).all()  # padded with the first
    pair.frames(0.1)
    third = pair.frames(0.2)
    assert third.wrist[:, 0, 0, 0].tolist() == [1, 2, 3]
    assert third.env[0, 0, 0] == 3 and third.t.tolist() == [0.0, 0.1, 0.2]
    assert not third.wrist.flags.writeable
    pair.reset()
    assert pair.frames(0.3).wrist[:, 0, 0, 0].tolist() == [4, 4, 4]
    assert len(pair.ages_s) == 4
    pair.close()
    assert wrist.closed and env.closed


def test_a_stale_frame_is_an_error_that_names_the_camera() -> None:
    pair = CameraPair(Scripted("wrist"), Scripted("env", lag_s=0.5), max_age_s=0.3)
    with pytest.raises(CameraError, match=r"env camera's newest frame is 0\.5\d* s old"):
        pair.frames(0.0)
    pair.close()


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="k must be >= 1"):
        CameraPair(Scripted("w"), Scripted("e"), k=0)
    with pytest.raises(ValueError, match="max_age_s"):
        CameraPair(Scripted("w"), Scripted("e"), max_age_s=0.0)
