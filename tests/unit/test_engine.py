"""The engine abstraction without Ray: option checks, in-order writing, errors passing through, and
that the local engine never imports Ray."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from imrl_ctrl.engine import Engine, EngineError, OrderedSink, run_tasks


def _square(x: int) -> int:
    if x < 0:
        raise ValueError(f"negative: {x}")
    return x * x


def test_options_are_checked() -> None:
    with pytest.raises(EngineError, match=r"--ray-address .* needs --engine ray"):
        Engine("local", 1, "10.0.0.1:6379")
    with pytest.raises(EngineError, match="--workers 0"):
        Engine("ray", 0)
    assert Engine("ray", 2).describe() == "ray, a local runtime of 2 CPUs"


def test_the_ordered_sink_writes_in_item_order() -> None:
    written: list[int] = []
    sink = OrderedSink(written.append, lambda r: r)
    for r in (2, 0, 3, 1, 4):
        sink(r)
    assert written == [0, 1, 2, 3, 4] and sink.waiting == 0


@pytest.mark.parametrize("workers", [1, 2])
def test_local_results_and_errors(workers: int) -> None:
    got: list[int] = []
    run_tasks(_square, [1, 2, 3], Engine("local", workers), got.append)
    assert sorted(got) == [1, 4, 9]
    with pytest.raises(ValueError, match="negative: -1"):
        run_tasks(_square, [1, -1], Engine("local", workers), got.append)


def test_ray_address_without_the_ray_engine_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from imrl_ctrl.cli.eval import main

    assert main(["--smoke", "--policy", "expert", "--ray-address", "auto", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "imrl-eval: error: --ray-address auto: needs --engine ray"


def test_the_local_engine_does_not_import_ray() -> None:
    code = (
        "import sys, imrl_ctrl.cli.eval, imrl_ctrl.cli.record, imrl_ctrl.cli.food_images, imrl_ctrl.engine; "
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_ray_address_where_nothing_listens_is_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    from imrl_ctrl.cli.eval import main

    argv = ["--smoke", "--policy", "expert", "--engine", "ray", "--ray-address", f"127.0.0.1:{port}"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"imrl-eval: error: --ray-address 127.0.0.1:{port}: nothing answers there" in err
    assert "ray start --head" in err


_DRIVER = '''
import os, sys, time
from pathlib import Path
from imrl_ctrl.engine import Engine, run_tasks

def task(folder: str) -> int:
    Path(folder, str(os.getpid())).write_text("")
    time.sleep(120)
    return 0

if __name__ == "__main__":
    run_tasks(task, [sys.argv[1]] * 4, Engine("local", 2), lambda r: None)
'''


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (an exited child no one has reaped yet)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_a_terminated_driver_stops_its_workers(tmp_path: Path) -> None:
    """kill (SIGTERM) of the driver, as a timeout or a scheduler sends it: the local pool's workers
    end with it. Before, only the driver ended and the workers kept running."""
    import signal
    import time

    script, pids = tmp_path / "driver.py", tmp_path / "pids"
    script.write_text(_DRIVER)
    pids.mkdir()
    driver = subprocess.Popen([sys.executable, str(script), str(pids)])
    try:
        deadline = time.monotonic() + 60
        while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = [int(p.name) for p in pids.iterdir()]
        assert len(workers) == 2, "the two workers never started their tasks"
        driver.send_signal(signal.SIGTERM)
        assert driver.wait(timeout=30) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), "a worker outlived its driver"
    finally:
        driver.kill()
        for p in pids.iterdir():
            if _alive(int(p.name)):
                os.kill(int(p.name), signal.SIGKILL)
