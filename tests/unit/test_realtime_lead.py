"""The realtime executor's switch lead follows its planning time, and a servo that refuses every
segment faults the run (logic only: a stand-in for the executor's state)."""

from __future__ import annotations

from types import MethodType, SimpleNamespace
from typing import Any

import numpy as np
import pytest

from imrl_ctrl.executor import StepError
from imrl_ctrl.realtime import MAX_SWITCH_LEAD_S, REFUSED_FAULT_COUNT, RealtimeExecutor


class _State:
    """The servo's state channel: the last segment id it saw and whether it took it."""

    def __init__(self) -> None:
        self.seen, self.taken = -1, False

    def read(self, new_only: bool = True) -> tuple[Any, Any]:
        meta = np.zeros(9)
        meta[3], meta[4] = self.seen, float(self.taken)
        return meta, np.zeros(12)


def _executor(plan_s: list[float]) -> Any:
    committed: list[bool] = []
    ex = SimpleNamespace(
        plan_s=plan_s,
        cfg=SimpleNamespace(switch_lead_s=0.04),
        ch=SimpleNamespace(state=_State()),
        pipeline=SimpleNamespace(committed_to=lambda seg, ok: committed.append(ok)),
        refused_in_row=0,
        _sent=None,
        committed=committed,
    )
    ex._lead = MethodType(RealtimeExecutor._lead, ex)
    ex._resolve_sent = MethodType(RealtimeExecutor._resolve_sent, ex)
    return ex


def test_the_lead_is_the_configured_one_until_planning_is_slower() -> None:
    assert _executor([])._lead() == 0.04
    assert _executor([0.02] * 10)._lead() == 0.04  # a quiet machine: 20 ms plans
    assert _executor([0.02] * 9 + [0.08])._lead() == pytest.approx(0.12)  # 1.5x the slowest of the last 10
    assert _executor([0.5] + [0.02] * 10)._lead() == 0.04  # older than the window: forgotten
    assert _executor([0.4])._lead() == MAX_SWITCH_LEAD_S


def test_refusals_in_a_row_fault_and_a_taken_segment_resets_them() -> None:
    ex = _executor([0.2] * 5)
    st = ex.ch.state
    for i in range(REFUSED_FAULT_COUNT - 1):
        ex._sent = SimpleNamespace(id=i)
        st.seen, st.taken = i, False
        ex._resolve_sent()
    assert ex.refused_in_row == REFUSED_FAULT_COUNT - 1 and ex.committed == [False] * (REFUSED_FAULT_COUNT - 1)
    ex._sent = SimpleNamespace(id=100)
    st.seen, st.taken = 100, True
    ex._resolve_sent()
    assert ex.refused_in_row == 0
    for i in range(REFUSED_FAULT_COUNT - 1):
        ex._sent = SimpleNamespace(id=200 + i)
        st.seen, st.taken = 200 + i, False
        ex._resolve_sent()
    ex._sent = SimpleNamespace(id=999)  # never seen by the servo: counts as refused
    with pytest.raises(StepError, match=r"refused 20 segments in a row .* up to 200 ms against a lead of 250 ms"):
        ex._resolve_sent()
