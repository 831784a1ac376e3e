"""The RTDE backend's status read: ur_rtde's getters each read the newest packet, so a packet can
arrive between two of them. A protective stop pauses the program in the same packet that sets its
safety bits; whichever getter the new packet arrives at, the stop must read as a protective stop,
never as "the control script is not running" (which a run reports as a different fault)."""

from __future__ import annotations

import pytest

from imrl_ctrl.backends.rtde import SAFETY_BIT_PROTECTIVE, RtdeBackend
from imrl_ctrl.config import RtdeConfig

RUNNING = {"getTimestamp": 1.000, "getRobotMode": 7, "getSafetyMode": 1, "getSafetyStatusBits": 1,
           "getRuntimeState": 2, "getSpeedScaling": 1.0}
#: the next packet: a protective stop (safety mode 3, bits 2 and 10) has paused the program (runtime state 4)
STOPPED = {"getTimestamp": 1.002, "getRobotMode": 7, "getSafetyMode": 3,
           "getSafetyStatusBits": SAFETY_BIT_PROTECTIVE | 1 << 10, "getRuntimeState": 4, "getSpeedScaling": 0.0}


class _Receive:
    """A receive interface whose packet changes from RUNNING to STOPPED after ``after`` getter calls."""

    def __init__(self, after: int) -> None:
        self.after, self.calls = after, 0

    def __getattr__(self, name: str) -> object:
        if name not in RUNNING:
            raise AttributeError(name)

        def get() -> float:
            packet = RUNNING if self.calls < self.after else STOPPED
            self.calls += 1
            return packet[name]

        return get


@pytest.mark.parametrize("after", range(len(RUNNING) + 1))
def test_a_protective_stop_arriving_mid_read_is_never_reported_as_a_stopped_script(after: int) -> None:
    b = RtdeBackend(RtdeConfig(host="127.0.0.1"))
    b.rtde_r = _Receive(after)
    st = b.status()
    assert b.rtde_r.calls == len(RUNNING)  # every field read once
    protective = bool(st.safety_status_bits & SAFETY_BIT_PROTECTIVE)
    if not protective:
        assert st.fault() is None, f"the stop arrived after {after} reads and read as {st.fault()!r}"
    if after == 0:
        assert protective and st.runtime_state == 4
    if after == len(RUNNING):
        assert not protective and st.runtime_state == 2 and st.fault() is None
