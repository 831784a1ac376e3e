"""The emulator's camera frames on a local port (default 30040), and the client that grabs them.

Wire format (TCP, one request and one reply at a time on a connection):
- request: a camera name and a newline, ``wrist_cam\\n`` or ``env_cam\\n``; with ``:rgbd`` after
  the name (``env_cam:rgbd\\n``), the camera as an RGB-D camera with its calibration;
- reply: a header ``>4sdHHI`` (magic, robot time [s], height, width, payload bytes), then the
  payload: ``IMRF`` and H*W*3 bytes of RGB; ``IMRD`` and the RGB, H*W float32 depth [m] along the
  optical axis, and 25 float64: K (3, 3) and T_base_cam (4, 4), row-major (``types.CameraModel``);
  or ``IMRE`` and a UTF-8 error message.

A frame is rendered when it is asked for, from a copy of the world's joint positions taken under
the controller's lock, in a renderer process per camera (the scene rebuilt there from its spec):
rendering (tens of milliseconds on a CPU) holds up neither the 500 Hz tick nor its interpreter.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import pickle
import socket
import struct
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from imrl_ctrl.camera import CameraError, CameraFrame
from imrl_ctrl.sim.cameras import CAMERAS, Cameras, RenderError, camera_model
from imrl_ctrl.sim.scene import SceneSpec, World
from imrl_ctrl.types import CameraModel, frozen_array

CAMERA_PORT = 30040
HEADER = struct.Struct(">4sdHHI")
MAGIC_FRAME, MAGIC_RGBD, MAGIC_ERROR = b"IMRF", b"IMRD", b"IMRE"
RGBD_SUFFIX = ":rgbd"
CALIBRATION_FLOATS = 25  # K (9) and T_base_cam (16)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("the connection closed mid-message")
        buf += chunk
    return bytes(buf)


def _render_main(spec: SceneSpec, camera: str, size: int, conn: Connection) -> None:  # pragma: no cover - a child
    """A renderer process: the scene rebuilt from its spec, one camera, frames on request."""
    world = World(spec)
    try:
        cams = Cameras(world.model, size)
    except RenderError as err:
        conn.send(str(err))
        return
    data = mujoco.MjData(world.model)
    m = world.model
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        qpos, active, depth = msg
        gone = world.active & ~active
        if gone.any():
            world.remove_particles(gone)  # eaten in the emulator: hidden here too
        data.qpos[:] = qpos
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        mujoco.mj_camlight(m, data)
        rgb = cams.render(data, camera).tobytes()
        if depth:
            cal = camera_model(m, data, camera, size)
            calib = np.concatenate([np.ravel(cal.K), np.ravel(cal.T_base_cam)]).astype(np.float64)
            rgb += cams.render_depth(data, camera).astype(np.float32).tobytes() + calib.tobytes()
        conn.send_bytes(rgb)


def payload_bytes(h: int, w: int, depth: bool) -> int:
    """Bytes of a frame's payload: RGB, plus float32 depth and the calibration for an RGB-D frame."""
    return h * w * 3 + ((h * w * 4 + CALIBRATION_FLOATS * 8) if depth else 0)


class _Renderer:
    """One camera rendered in its own process: a render (tens of ms on a CPU) holds no lock and
    no interpreter lock that the 500 Hz tick needs. Started on its first frame."""

    def __init__(self, spec: SceneSpec, camera: str, size: int) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.size = size
        self.proc = ctx.Process(
            target=_render_main, args=(spec, camera, size, child), name=f"imrl-ursim-{camera}", daemon=True
        )
        self.proc.start()
        child.close()
        self.lock = threading.Lock()

    def render(self, qpos: NDArray[np.float64], active: NDArray[np.bool_], depth: bool = False) -> bytes:
        """The frame's payload: RGB, and with ``depth`` the depth and calibration (module docstring)."""
        with self.lock:
            try:
                self.conn.send((qpos, active, depth))
                raw = self.conn.recv_bytes()
            except (EOFError, OSError) as err:
                raise RenderError(f"the renderer process ended (exit code {self.proc.exitcode}): {err}") from None
        if len(raw) != payload_bytes(self.size, self.size, depth):  # its error message, pickled
            raise RenderError(pickle.loads(raw))
        return raw

    def close(self) -> None:
        with contextlib.suppress(OSError, EOFError):
            self.conn.send(None)
        self.proc.join(timeout=2.0)
        if self.proc.is_alive():
            self.proc.kill()


class FrameServer:
    """Renders the scene's cameras for clients (``handle`` runs one connection), each camera in
    its own renderer process, from a copy of the state taken under the controller's lock."""

    def __init__(self, world: Any, lock: Any, clock: Callable[[], float], size: int) -> None:
        """``clock()``: the robot time [s] of the state being copied (called under ``lock``)."""
        self.world, self.lock, self.clock, self.size = world, lock, clock, size
        self.served = 0
        self.render_s = 0.0
        self._renderers: dict[str, _Renderer] = {}
        self._start_lock = threading.Lock()

    def _renderer(self, camera: str) -> _Renderer:
        with self._start_lock:
            if camera not in self._renderers:
                self._renderers[camera] = _Renderer(self.world.scene, camera, self.size)
            return self._renderers[camera]

    def _send_error(self, sock: socket.socket, msg: str) -> None:
        text = msg.encode()
        sock.sendall(HEADER.pack(MAGIC_ERROR, 0.0, 0, 0, len(text)) + text)

    def handle(self, sock: socket.socket) -> None:
        for raw in sock.makefile("rb"):
            name = raw.decode(errors="replace").strip()
            depth = name.endswith(RGBD_SUFFIX)
            name = name.removesuffix(RGBD_SUFFIX)
            if name not in CAMERAS:
                self._send_error(sock, f"unknown camera {name!r} (this scene has {', '.join(CAMERAS)})")
                continue
            renderer = self._renderer(name)
            with self.lock:
                qpos, active, t = self.world.data.qpos.copy(), self.world.active.copy(), float(self.clock())
            t0 = time.perf_counter()
            try:
                payload = renderer.render(qpos, active, depth)
            except RenderError as err:
                self._send_error(sock, str(err))
                return
            self.render_s += time.perf_counter() - t0
            self.served += 1
            magic = MAGIC_RGBD if depth else MAGIC_FRAME
            sock.sendall(HEADER.pack(magic, t, self.size, self.size, len(payload)) + payload)

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()


class UrsimCamera:
    """A ``Camera`` reading one of an ``imrl-ursim``'s cameras over its frame port."""

    def __init__(
        self,
        host: str,
        camera: str,
        port: int = CAMERA_PORT,
        timeout_s: float = 1.0,
        first_timeout_s: float = 30.0,
        *,
        depth: bool = False,
    ) -> None:
        """``timeout_s``: for one frame; ``first_timeout_s`` for the first (it starts the emulator's
        renderer process: seconds). ``depth``: an RGB-D camera (its frames carry depth and calibration)."""
        if camera not in CAMERAS:
            raise CameraError(f"unknown camera {camera!r}: imrl-ursim serves {', '.join(CAMERAS)}")
        self.name, self.host, self.port, self.depth = camera, host, port, depth
        self.robot_t = float("nan")  # the emulator's time [s] of the last frame
        try:
            self.sock = socket.create_connection((host, port), timeout=first_timeout_s)
        except OSError as err:
            raise CameraError(
                f"no camera frames at {host}:{port} ({err}): imrl-ursim serves them there "
                "(imrl-ursim --camera-port PORT); a real robot needs its own camera source"
            ) from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.timeout_s = timeout_s

    def grab(self) -> CameraFrame:
        t_host = time.monotonic()
        try:
            self.sock.sendall((self.name + (RGBD_SUFFIX if self.depth else "") + "\n").encode())
            magic, t, h, w, n = HEADER.unpack(_recv_exact(self.sock, HEADER.size))
            payload = _recv_exact(self.sock, n)
        except OSError as err:  # timeouts and closed connections
            raise CameraError(f"the {self.name} camera at {self.host}:{self.port} stopped answering ({err})") from None
        if magic == MAGIC_ERROR:
            raise CameraError(f"the {self.name} camera at {self.host}:{self.port}: {payload.decode(errors='replace')}")
        if magic != (MAGIC_RGBD if self.depth else MAGIC_FRAME) or n != payload_bytes(h, w, self.depth):
            raise CameraError(f"the {self.name} camera at {self.host}:{self.port} sent a malformed frame")
        self.robot_t = t
        self.sock.settimeout(self.timeout_s)  # the renderer runs: from now on a frame is quick
        rgb = np.frombuffer(payload, dtype=np.uint8, count=h * w * 3).reshape(h, w, 3)
        if not self.depth:
            return CameraFrame(t_host, rgb)
        depth = np.frombuffer(payload, dtype=np.float32, count=h * w, offset=h * w * 3).reshape(h, w)
        cal = np.frombuffer(payload, dtype=np.float64, count=CALIBRATION_FLOATS, offset=h * w * 7)
        camera = CameraModel(K=frozen_array(cal[:9].reshape(3, 3)), T_base_cam=frozen_array(cal[9:].reshape(4, 4)))
        return CameraFrame(t_host, rgb, depth=depth, camera=camera)

    def close(self) -> None:
        self.sock.close()
