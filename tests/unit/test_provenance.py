"""imrl_ctrl.provenance: a run folder's inputs.json says which data files it read, and what differs now."""

from __future__ import annotations

from pathlib import Path

import pytest

from imrl_ctrl.config import ConfigError
from imrl_ctrl.provenance import changed_inputs, recorded_inputs, require_same_inputs, write_inputs


def test_a_run_records_its_inputs_and_names_each_that_differs_later(tmp_path: Path) -> None:
    a, b = tmp_path / "demos.hdf5", tmp_path / "images.hdf5"
    a.write_bytes(b"first recording")
    b.write_bytes(b"images")
    run = tmp_path / "run"
    assert recorded_inputs(run) is None and changed_inputs(run, [a]) == []  # nothing recorded: nothing to tell
    write_inputs(run, [a, b])
    assert [f["bytes"] for f in recorded_inputs(run) or []] == [15, 6]
    assert changed_inputs(run, [a, b]) == []
    require_same_inputs(run, [a, b], "run x:")  # the same data: no error
    a.write_bytes(b"second recording")
    (changed,) = changed_inputs(run, [a, b])
    assert str(a) in changed and "has changed" in changed and "15 bytes" in changed and "now 16 bytes" in changed
    b.unlink()
    assert any("no longer exists" in c for c in changed_inputs(run, [a, b]))
    c = tmp_path / "other.hdf5"
    c.write_bytes(b"x")
    lines = changed_inputs(run, [c])
    assert any("no longer names" in x for x in lines) and any(f"now also reads {c}" in x for x in lines)
    with pytest.raises(ConfigError, match=r"run x: .*was trained on other data.*move .* away"):
        require_same_inputs(run, [a], "run x:")


def test_an_unreadable_record_is_a_config_error(tmp_path: Path) -> None:
    (tmp_path / "inputs.json").write_text('{"format": "something-else", "files": []}')
    with pytest.raises(ConfigError, match="not a readable imrl-inputs/1 record"):
        recorded_inputs(tmp_path)
