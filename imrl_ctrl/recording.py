"""Recording demonstrations: a Policy wrapper that records every step, and the HDF5 writer.

``RecordingPolicy`` wraps any Policy (the scripted expert by default) and records, at each policy
step where the inner policy returned a target, what a learned policy will see and what it must
output, plus the simulator's ground-truth labels. A demo is the steps from one ``reset`` (the
executor resets the policy at every scoop) up to and including the first target that says
``done`` (the metrics hold after it is not part of the demonstration; a policy that never says
done is recorded until the scoop ends). ``DemoWriter`` writes the layout of ``policies.demos``.
"""

from __future__ import annotations

import builtins
import datetime
import json
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from imrl_ctrl import __version__
from imrl_ctrl.sim.labels import fullness_of
from imrl_ctrl.sim.metrics import ScoopResult
from imrl_ctrl.sim.planning import tip_params
from imrl_ctrl.sim.privileged import SimPrivileged
from imrl_ctrl.types import JointTarget, Observation, Policy
from policies.demos import LAYOUT_VERSION, OBS_KEYS, demo_name
from policies.geometry import SCOOP_POINT_M_PX, SCOOP_POINT_R_PX, EmptyMaskError, scoop_point

#: every VALID_EVERY-th demo (index N with N % VALID_EVERY == VALID_EVERY - 1) is in mask/valid
VALID_EVERY = 10


class RecordingError(RuntimeError):
    """Recording cannot go on as asked; the message says how to fix it."""


class OutputExistsError(RecordingError):
    """The output file exists and overwriting was not asked for."""


@dataclass(frozen=True)
class DemoSteps:
    """One demo's recorded steps. T steps; H x W the render size.

    t: (T,) [s]; eye_in_hand_rgb, env_rgb: (T, H, W, 3) uint8; env_depth: (T, H, W) float16 [m];
    joint_pos: (T, 6) [rad]; tip_pose: (T, 5) the spoon tip at joint_pos (x, y, z [m], pitch, yaw
    [rad]); joint_vel: (T, 6) [rad/s]; actions: (T, 6) [rad]; tip_targets: (T, 5) the tip at each
    action; env_camera_intrinsics (9,), env_camera_pose (16,): the environment camera's calibration (row-major);
    phase: T names; eye_in_hand_food_mask,
    env_food_mask: (T, H, W) bool; scoop_point: (T, 2) float32 normalised (x, y), NaN where
    invalid; scoop_point_valid: (T,) bool; fullness: (T,) float32 in [0, 1]; food, property,
    bowl: the scene's labels (from the simulator); done: the last step's target said done.
    """

    t: NDArray[np.float64]
    eye_in_hand_rgb: NDArray[np.uint8]
    env_rgb: NDArray[np.uint8]
    env_depth: NDArray[np.float16]
    joint_pos: NDArray[np.float64]
    tip_pose: NDArray[np.float64]
    joint_vel: NDArray[np.float64]
    actions: NDArray[np.float64]
    tip_targets: NDArray[np.float64]
    env_camera_intrinsics: NDArray[np.float64]
    env_camera_pose: NDArray[np.float64]
    phase: tuple[str, ...]
    eye_in_hand_food_mask: NDArray[np.bool_]
    env_food_mask: NDArray[np.bool_]
    scoop_point: NDArray[np.float32]
    scoop_point_valid: NDArray[np.bool_]
    fullness: NDArray[np.float32]
    food: str
    property: str
    bowl: str
    done: bool

    @builtins.property  # the field "property" shadows the builtin in this class body
    def num_samples(self) -> int:
        return int(self.t.shape[0])

    def obs(self) -> dict[str, NDArray[Any]]:
        """The observation arrays by their HDF5 key (``policies.demos.OBS_KEYS``)."""
        return {k: getattr(self, k) for k in OBS_KEYS}


def scoop_point_of(mask: NDArray[np.bool_]) -> tuple[float, float, bool]:
    """Normalised (x, y) of the scoop point on a food mask (H, W), and whether there was one
    (NaN, NaN, False for an empty mask)."""
    try:
        sp = scoop_point(mask, r=SCOOP_POINT_R_PX, m=SCOOP_POINT_M_PX)
    except EmptyMaskError:
        return float("nan"), float("nan"), False
    return sp.x, sp.y, True


class RecordingPolicy:
    """Wraps ``inner`` (same Policy protocol) and records each step it returns a target for.

    It needs camera frames and, in the privileged observation, the ground-truth food masks: run it
    through ``run_scoops(..., masks=True)`` (the sim backend's ``SimObserver(masks=True)``).
    ``take()`` hands over the steps since the last ``reset``; ``reset`` starts the next demo
    (steps not taken by then are dropped). Thread-safe: ``act`` may run in the policy thread.
    """

    needs_frames = True

    def __init__(self, inner: Policy) -> None:
        self.inner = inner
        self.name: str = inner.name
        self._lock = threading.Lock()
        self._rows: list[dict[str, Any]] = []
        self._labels: tuple[str, str, str] | None = None
        self._done = False

    @property
    def plan_info(self) -> Any:
        """The inner policy's ``plan_info`` (what the expert's last plan chose), if it has one."""
        return getattr(self.inner, "plan_info", None)

    def reset(self, *, seed: int | None = None) -> None:
        self.inner.reset(seed=seed)
        with self._lock:
            self._rows, self._labels, self._done = [], None, False

    def act(self, obs: Observation) -> JointTarget | None:
        target = self.inner.act(obs)
        if target is None or self._done:
            return target
        row = self._row(obs, target)
        with self._lock:
            self._rows.append(row)
            self._done = target.done
        return target

    def _row(self, obs: Observation, target: JointTarget) -> dict[str, Any]:
        priv = obs.privileged
        if obs.frames is None:
            raise RecordingError("RecordingPolicy got an observation without camera frames; the observer must render")
        if not isinstance(priv, SimPrivileged) or priv.food_masks is None:
            raise RecordingError(
                "RecordingPolicy needs the simulator's food masks in the observation: run it with "
                "run_scoops(..., masks=True) on the sim backend (SimObserver(masks=True))"
            )
        if self._labels is None:
            self._labels = (priv.food.name, priv.food.property, priv.bowl.config.name)
        fr = obs.frames
        if fr.env_depth is None or fr.env_camera is None:
            raise RecordingError("RecordingPolicy needs the environment camera's depth and calibration in the frames")
        env_mask = priv.food_masks["env_cam"]
        x, y, valid = scoop_point_of(env_mask)
        return {
            "t": obs.t,
            "eye_in_hand_rgb": np.array(fr.wrist[-1], dtype=np.uint8),
            "env_rgb": np.array(fr.env, dtype=np.uint8),
            "env_depth": np.array(fr.env_depth, dtype=np.float16),
            "env_camera_intrinsics": np.asarray(fr.env_camera.K, dtype=np.float64).ravel(),
            "env_camera_pose": np.asarray(fr.env_camera.T_base_cam, dtype=np.float64).ravel(),
            "joint_pos": np.array(obs.q, dtype=np.float64),
            "tip_pose": tip_params(obs.q),
            "joint_vel": np.array(obs.dq, dtype=np.float64),
            "actions": np.array(target.q, dtype=np.float64),
            "tip_targets": tip_params(target.q),
            "phase": target.phase,
            "eye_in_hand_food_mask": np.array(priv.food_masks["wrist_cam"], dtype=bool),
            "env_food_mask": np.array(env_mask, dtype=bool),
            "scoop_point": (x, y),
            "scoop_point_valid": valid,
            "fullness": fullness_of(priv.particles_m, priv.radii_m, priv.bowl, priv.bowl_origin_m),
        }

    def take(self) -> DemoSteps | None:
        """The steps recorded since the last reset (or take), or None if there were none."""
        with self._lock:
            rows, labels, done = self._rows, self._labels, self._done
            self._rows = []
        if not rows or labels is None:
            return None

        def col(key: str, dtype: Any) -> NDArray[Any]:
            return np.asarray(np.stack([np.asarray(r[key]) for r in rows]), dtype=dtype)

        return DemoSteps(
            t=col("t", np.float64),
            eye_in_hand_rgb=col("eye_in_hand_rgb", np.uint8),
            env_rgb=col("env_rgb", np.uint8),
            env_depth=col("env_depth", np.float16),
            joint_pos=col("joint_pos", np.float64),
            tip_pose=col("tip_pose", np.float64),
            joint_vel=col("joint_vel", np.float64),
            actions=col("actions", np.float64),
            tip_targets=col("tip_targets", np.float64),
            env_camera_intrinsics=np.asarray(rows[0]["env_camera_intrinsics"]),
            env_camera_pose=np.asarray(rows[0]["env_camera_pose"]),
            phase=tuple(str(r["phase"]) for r in rows),
            eye_in_hand_food_mask=col("eye_in_hand_food_mask", np.bool_),
            env_food_mask=col("env_food_mask", np.bool_),
            scoop_point=col("scoop_point", np.float32),
            scoop_point_valid=col("scoop_point_valid", np.bool_),
            fullness=col("fullness", np.float32),
            food=labels[0],
            property=labels[1],
            bowl=labels[2],
            done=done,
        )


def repository_version() -> str:
    """``imrl <version>`` plus the git commit of the checkout, when there is one ("+modified" if dirty)."""
    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return f"imrl {__version__}"
    return f"imrl {__version__} (git {rev}{'+modified' if dirty else ''})"


def env_args(env_kwargs: dict[str, Any]) -> str:
    """robomimic's ``data.attrs['env_args']``: a JSON string with env_name, type, env_kwargs."""
    return json.dumps({"env_name": "imrl_scoop_mujoco", "type": "imrl", "env_kwargs": env_kwargs})


_IMAGE_KEYS = {k for k, s in OBS_KEYS.items() if "H" in s.tail}


class DemoWriter:
    """Writes demos to an HDF5 file laid out as robomimic does (``policies.demos``), incrementally:
    the file is opened, a finished demo written with the totals and filter keys, and closed again,
    so while a demo is being simulated the file on disk is complete and consistent, and a crash or
    Ctrl-C loses at most the demo in progress. An existing file is refused unless ``overwrite``.

    Filter keys: ``mask/valid`` holds every ``VALID_EVERY``-th demo (index N % 10 == 9),
    ``mask/train`` the others, ``mask/success`` the demos whose scoop succeeded.
    """

    def __init__(self, path: str | Path, env_args_json: str, *, overwrite: bool = False, gzip_level: int = 4) -> None:
        import h5py  # imported here: only recording needs it

        self._h5py = h5py
        self.path = Path(path)
        self.gzip_level = gzip_level
        if self.path.exists() and not overwrite:
            raise OutputExistsError(f"{self.path} exists; pass --overwrite to replace it, or choose another --out")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            f = h5py.File(self.path, "w")
        except OSError as err:
            raise RecordingError(f"cannot create {self.path}: {err}") from None
        with f:
            data = f.create_group("data")
            data.attrs["total"] = 0
            data.attrs["env_args"] = env_args_json
            data.attrs["date"] = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
            data.attrs["repository_version"] = repository_version()
            data.attrs["layout_version"] = LAYOUT_VERSION
            f.create_group("mask")
            self._write_masks(f, [], [])
        self.demos = 0
        self.samples = 0
        self._successes: list[str] = []
        self._names: list[str] = []

    def _write_masks(self, f: Any, names: list[str], successes: list[str]) -> None:
        valid = [n for i, n in enumerate(names) if i % VALID_EVERY == VALID_EVERY - 1]
        keys = {"train": [n for n in names if n not in valid], "valid": valid, "success": successes}
        for key, members in keys.items():
            if key in f["mask"]:
                del f["mask"][key]
            f["mask"].create_dataset(key, data=np.array([n.encode() for n in members], dtype="S16"))

    def add_demo(
        self,
        steps: DemoSteps,
        *,
        fill_fraction: float,
        seed: int,
        result: ScoopResult | None,
        policy: str,
        scoop_index: int = 0,
    ) -> str:
        """Append one demo (flushed and closed before returning); returns its name. ``result``:
        the scoop's score (None if the scoop was never scored: outcome 'unscored', no success)."""
        T = steps.num_samples
        if T == 0:
            raise RecordingError("a demo needs at least one recorded step")
        success = bool(result is not None and result.success and steps.done)
        rewards = np.zeros(T)
        rewards[-1] = 1.0 if success else 0.0
        dones = np.zeros(T, dtype=np.uint8)
        dones[-1] = 1
        name = demo_name(self.demos)
        with self._h5py.File(self.path, "a") as f:
            g = f["data"].create_group(name)
            try:
                obs = g.create_group("obs")
                for key, arr in steps.obs().items():
                    if key in _IMAGE_KEYS:
                        chunks = (1, *arr.shape[1:])  # one frame per chunk
                        obs.create_dataset(
                            key, data=arr, chunks=chunks, compression="gzip", compression_opts=self.gzip_level
                        )
                    else:
                        obs.create_dataset(key, data=arr)
                g.create_dataset("actions", data=steps.actions)
                g.create_dataset("tip_targets", data=steps.tip_targets)
                g.create_dataset("rewards", data=rewards)
                g.create_dataset("dones", data=dones)
                g.create_dataset("phase", data=np.array([p.encode() for p in steps.phase], dtype="S"))
                attrs: dict[str, Any] = {
                    "num_samples": T,
                    "food": steps.food,
                    "property": steps.property,
                    "bowl": steps.bowl,
                    "fill_fraction": float(fill_fraction),
                    "seed": int(seed),
                    "scoop_index": int(scoop_index),
                    "outcome": result.outcome if result is not None else "unscored",
                    "success": success,
                    "scooped_count": result.scooped_count if result is not None else 0,
                    "policy": policy,
                    "env_camera_intrinsics": np.asarray(steps.env_camera_intrinsics, dtype=np.float64).reshape(9),
                    "env_camera_pose": np.asarray(steps.env_camera_pose, dtype=np.float64).reshape(16),
                }
                g.attrs.update(attrs)
                successes = [*self._successes, name] if success else self._successes
                self._write_masks(f, [*self._names, name], successes)
                f["data"].attrs["total"] = self.samples + T
            except BaseException:  # Ctrl-C or an error mid-demo: leave the file as it was before it
                del f["data"][name]
                self._write_masks(f, self._names, self._successes)
                f["data"].attrs["total"] = self.samples
                raise
        self._names.append(name)
        self._successes = successes
        self.demos += 1
        self.samples += T
        return name

    @property
    def size_bytes(self) -> int:
        return self.path.stat().st_size
