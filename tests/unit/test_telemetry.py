"""Telemetry: bounded tick buffer, npz arrays, JSONL events."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imrl_ctrl.telemetry import SCALARS, VECTORS, SectionTimer, Telemetry


def _record(tel: Telemetry, i: int) -> None:
    scalars = tuple(float(i * 10 + j) for j in range(len(SCALARS)))
    vectors = tuple(np.full(6, float(i * 100 + j)) for j in range(len(VECTORS)))
    tel.tick(scalars, vectors)


def test_ticks_are_recorded_and_saved_with_the_right_shapes(tmp_path: Path) -> None:
    tel = Telemetry(max_ticks=100, chunk=4)  # small chunk: the buffer grows several times
    for i in range(11):
        _record(tel, i)
    assert tel.ticks == 11 and tel.dropped == 0
    files = tel.save(tmp_path / "out")
    assert files == {"telemetry": "telemetry.npz", "events": "events.jsonl"}
    with np.load(tmp_path / "out" / files["telemetry"]) as npz:
        assert set(npz.files) == {*SCALARS, *VECTORS, "dropped"}
        for j, name in enumerate(SCALARS):
            assert npz[name].shape == (11,)
            np.testing.assert_array_equal(npz[name], [i * 10 + j for i in range(11)])
        for j, name in enumerate(VECTORS):
            assert npz[name].shape == (11, 6)
            np.testing.assert_array_equal(npz[name][:, 0], [i * 100 + j for i in range(11)])
        assert int(npz["dropped"]) == 0


def test_save_with_no_ticks(tmp_path: Path) -> None:
    Telemetry().save(tmp_path)
    with np.load(tmp_path / "telemetry.npz") as npz:
        assert npz["t_actual"].shape == (0,) and npz["q_target"].shape == (0, 6)
    assert (tmp_path / "events.jsonl").read_text() == ""


def test_records_past_max_ticks_are_dropped_and_counted(tmp_path: Path) -> None:
    tel = Telemetry(max_ticks=5, chunk=2)
    for i in range(8):
        _record(tel, i)  # never raises
    assert tel.ticks == 5 and tel.dropped == 3
    np.testing.assert_array_equal(tel.column("t_scheduled"), [0.0, 10.0, 20.0, 30.0, 40.0])  # the first 5 kept
    tel.save(tmp_path)
    with np.load(tmp_path / "telemetry.npz") as npz:
        assert npz["lateness"].shape == (5,) and npz["q_measured"].shape == (5, 6)
        assert int(npz["dropped"]) == 3


def test_column_is_a_copy() -> None:
    tel = Telemetry(max_ticks=3)
    _record(tel, 1)
    col = tel.column("q_setpoint")
    col[:] = -1.0
    assert np.all(tel.column("q_setpoint") == 101.0)


def test_unknown_column_raises() -> None:
    with pytest.raises(ValueError):
        Telemetry().column("not_a_column")


def test_events_are_jsonl_with_numpy_values(tmp_path: Path) -> None:
    tel = Telemetry()
    tel.event(1.23456789, "phase", name="dip")
    tel.event(np.float64(2.5), "intervention", q=np.arange(3.0), n=np.int64(4), x=np.float32(0.5), ok=np.bool_(True))
    tel.event(3.0, "fault", reason="late ticks", nested={"a": np.array([[1, 2], [3, 4]])})
    tel.save(tmp_path)
    lines = (tmp_path / "events.jsonl").read_text().splitlines()
    assert len(lines) == 3
    events = [json.loads(line) for line in lines]
    assert events[0] == {"t": 1.234568, "kind": "phase", "name": "dip"}
    assert events[1] == {"t": 2.5, "kind": "intervention", "q": [0.0, 1.0, 2.0], "n": 4, "x": 0.5, "ok": True}
    assert events[2]["nested"] == {"a": [[1, 2], [3, 4]]}


def test_unserialisable_event_value_raises_naming_the_type(tmp_path: Path) -> None:
    tel = Telemetry()
    tel.event(0.0, "bad", thing=object())
    with pytest.raises(TypeError, match="object"):
        tel.save(tmp_path)


def test_section_timer_measures_a_non_negative_duration() -> None:
    with SectionTimer() as timer:
        sum(range(1000))
    assert timer.elapsed >= 0.0
