"""Demonstration files: HDF5 laid out as robomimic does, read with h5py and numpy alone.

This module is the one definition of the layout: ``imrl-record`` (``imrl_ctrl.recording``) writes
by it and training code reads through ``DemoFile``. T is a demo's number of samples (policy steps),
H x W the render size::

    data                        attrs: total (samples over all demos), env_args (JSON string),
                                       date (ISO 8601), repository_version, layout_version
      demo_N                    attrs: num_samples, food, property, bowl, fill_fraction, seed,
                                       scoop_index, outcome, success, scooped_count, policy,
                                       env_camera_intrinsics (9,), env_camera_pose (16,): the environment
                                       camera's calibration (types.CameraModel, row-major)
        obs/eye_in_hand_rgb     (T, H, W, 3) uint8   wrist camera, latest frame
        obs/env_rgb             (T, H, W, 3) uint8   environment camera
        obs/joint_pos           (T, 6) float64 [rad]
        obs/joint_vel           (T, 6) float64 [rad/s]
        obs/env_depth           (T, H, W) float16 [m] environment camera depth (along its optical axis)
        obs/tip_pose            (T, 5) float64       spoon tip at joint_pos: x, y, z [m] (base frame), pitch, yaw [rad]
        obs/eye_in_hand_food_mask (T, H, W) bool     ground-truth target-food mask, wrist camera
        obs/env_food_mask       (T, H, W) bool       same, environment camera
        obs/scoop_point         (T, 2) float32       (x, y) on env_food_mask, normalised to (0, 1); NaN if invalid
        obs/scoop_point_valid   (T,) bool            False where the env mask was empty
        obs/fullness            (T,) float32         bowl fullness in [0, 1]
        obs/t                   (T,) float64 [s]     observation time (simulated)
        actions                 (T, 6) float64 [rad] the next joint target the policy returned
        tip_targets             (T, 5) float64       the spoon tip at that target, as obs/tip_pose
        rewards                 (T,) float64         1 on the last step of a successful scoop, else 0
        dones                   (T,) uint8           1 on the last step
        phase                   (T,) bytes           the policy's phase name per step
    mask/<filter key>           (n,) bytes           demo names: train, valid, success

Pixel (row, col) of a normalised point (x, y) is ``(floor(y * H), floor(x * W))``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import h5py
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ACTION_DIM",
    "DEMO_ATTRS",
    "LAYOUT_VERSION",
    "OBS_KEYS",
    "Demo",
    "DemoFile",
    "DemoFormatError",
    "KeySpec",
    "LabelVocabulary",
    "demo_name",
]

LAYOUT_VERSION = 2  # 2: the environment camera's depth and calibration, the tip poses
ACTION_DIM = 6
TIP_DIM = 5


@dataclass(frozen=True)
class KeySpec:
    """One dataset of a demo: ``dtype``, and its shape after the leading T (an int is a fixed size,
    ``"H"`` / ``"W"`` the render size, the same in every image and mask of a file)."""

    dtype: type[np.generic]
    tail: tuple[int | str, ...]
    unit: str


OBS_KEYS: dict[str, KeySpec] = {
    "eye_in_hand_rgb": KeySpec(np.uint8, ("H", "W", 3), ""),
    "env_rgb": KeySpec(np.uint8, ("H", "W", 3), ""),
    "env_depth": KeySpec(np.float16, ("H", "W"), "m"),
    "joint_pos": KeySpec(np.float64, (ACTION_DIM,), "rad"),
    "tip_pose": KeySpec(np.float64, (TIP_DIM,), "m, rad"),
    "joint_vel": KeySpec(np.float64, (ACTION_DIM,), "rad/s"),
    "eye_in_hand_food_mask": KeySpec(np.bool_, ("H", "W"), ""),
    "env_food_mask": KeySpec(np.bool_, ("H", "W"), ""),
    "scoop_point": KeySpec(np.float32, (2,), "normalised"),
    "scoop_point_valid": KeySpec(np.bool_, (), ""),
    "fullness": KeySpec(np.float32, (), ""),
    "t": KeySpec(np.float64, (), "s"),
}
DEMO_KEYS: dict[str, KeySpec] = {
    "actions": KeySpec(np.float64, (ACTION_DIM,), "rad"),
    "tip_targets": KeySpec(np.float64, (TIP_DIM,), "m, rad"),
    "rewards": KeySpec(np.float64, (), ""),
    "dones": KeySpec(np.uint8, (), ""),
    "phase": KeySpec(np.bytes_, (), ""),
}
DATA_ATTRS = ("total", "env_args", "date", "repository_version", "layout_version")
DEMO_ATTRS = (
    "num_samples",
    "food",
    "property",
    "bowl",
    "fill_fraction",
    "seed",
    "scoop_index",
    "outcome",
    "success",
    "scooped_count",
    "policy",
    "env_camera_intrinsics",
    "env_camera_pose",
)
_DEMO_RE = re.compile(r"^demo_(\d+)$")


def demo_name(index: int) -> str:
    """The group name of demo ``index`` (0-based): ``demo_<index>``."""
    return f"demo_{index}"


class DemoFormatError(ValueError):
    """A file is not a demonstration file of this layout; the message names the key and the fix."""


@dataclass(frozen=True)
class LabelVocabulary:
    """The label values found in a file, sorted: the class lists of the food and property heads."""

    food: tuple[str, ...]
    property: tuple[str, ...]
    bowl: tuple[str, ...]


@dataclass(frozen=True)
class Demo:
    """One demo's arrays (shapes and units in the module docstring) and attrs (plain Python values)."""

    name: str
    obs: dict[str, NDArray[Any]]
    actions: NDArray[np.float64]
    tip_targets: NDArray[np.float64]
    rewards: NDArray[np.float64]
    dones: NDArray[np.uint8]
    phase: tuple[str, ...]
    attrs: dict[str, Any]

    @property
    def num_samples(self) -> int:
        return int(self.actions.shape[0])


def _plain(v: Any) -> Any:
    """An HDF5 attribute as a plain Python value."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _sort_key(name: str) -> int:
    m = _DEMO_RE.match(name)
    return int(m.group(1)) if m else -1


class DemoFile:
    """A demonstration file opened read-only and validated (every group, dataset, shape, dtype and
    attribute of the layout). Raises FileNotFoundError for a missing file and DemoFormatError
    naming the first missing or malformed key otherwise. Use as a context manager, or ``close()``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"demonstration file {self.path} does not exist; record one with imrl-record")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as err:
            raise DemoFormatError(f"{self.path}: not a readable HDF5 file ({err})") from None
        try:
            self._validate()
        except BaseException:
            self._f.close()
            raise

    # --- validation -------------------------------------------------------------------------------
    def _fail(self, what: str) -> DemoFormatError:
        return DemoFormatError(
            f"{self.path}: {what}; files written by imrl-record have this layout (see policies/demos.py)"
        )

    def _group(self, key: str) -> h5py.Group:
        g = self._f.get(key)
        if not isinstance(g, h5py.Group):
            raise self._fail(f"missing group {key!r}")
        return g

    def _validate(self) -> None:
        data = self._group("data")
        for a in DATA_ATTRS:
            if a not in data.attrs:
                raise self._fail(f"group 'data' lacks attribute {a!r}")
        version = int(data.attrs["layout_version"])
        if version != LAYOUT_VERSION:
            raise DemoFormatError(
                f"{self.path}: written with layout version {version}; this version reads layout {LAYOUT_VERSION} "
                "(it adds the environment camera's depth and calibration and the tip poses): record the demos "
                "again with imrl-record"
            )
        try:
            self.env_args: dict[str, Any] = json.loads(_plain(data.attrs["env_args"]))
        except (json.JSONDecodeError, TypeError) as err:
            raise self._fail(f"data.attrs['env_args'] is not a JSON string ({err})") from None
        names = sorted((k for k in data if _DEMO_RE.match(k)), key=_sort_key)
        others = [k for k in data if not _DEMO_RE.match(k)]
        if others:
            raise self._fail(f"group 'data' holds {others[0]!r}, which is not a demo_N group")
        size: dict[str, int] = {}
        total = 0
        for name in names:
            total += self._validate_demo(name, size)
        if int(data.attrs["total"]) != total:
            raise self._fail(f"data.attrs['total'] is {int(data.attrs['total'])} but the demos hold {total} samples")
        self._names = names
        mask = self._group("mask")
        for key in mask:
            for n in self._filter(key):
                if n not in data:
                    raise self._fail(f"filter key mask/{key} names {n!r}, which is not a demo in 'data'")

    def _validate_demo(self, name: str, size: dict[str, int]) -> int:
        g = self._group(f"data/{name}")
        for a in DEMO_ATTRS:
            if a not in g.attrs:
                raise self._fail(f"data/{name} lacks attribute {a!r}")
        T = int(g.attrs["num_samples"])
        self._group(f"data/{name}/obs")
        checks = [(f"obs/{k}", s) for k, s in OBS_KEYS.items()] + list(DEMO_KEYS.items())
        for key, spec in checks:
            ds = g.get(key)
            where = f"data/{name}/{key}"
            if not isinstance(ds, h5py.Dataset):
                raise self._fail(f"missing dataset {where!r}")
            ok_dtype = ds.dtype.kind == "S" if spec.dtype is np.bytes_ else ds.dtype == np.dtype(spec.dtype)
            if not ok_dtype:
                raise self._fail(f"{where} has dtype {ds.dtype}, expected {np.dtype(spec.dtype)}")
            want: list[int] = [T]
            for dim, n in zip(spec.tail, ds.shape[1:], strict=False):
                want.append(size.setdefault(dim, n) if isinstance(dim, str) else dim)
            if len(ds.shape) != 1 + len(spec.tail) or list(ds.shape) != want:
                shape = ", ".join(["T", *map(str, spec.tail)])
                raise self._fail(f"{where} has shape {ds.shape}, expected ({shape}) with T = num_samples = {T}")
        return T

    def _filter(self, key: str) -> list[str]:
        return [_plain(n) for n in self._f["mask"][key][()]]

    # --- reading ------------------------------------------------------------------------------------
    @property
    def total(self) -> int:
        """Samples over all demos."""
        return int(self._f["data"].attrs["total"])

    @property
    def attrs(self) -> dict[str, Any]:
        """The attributes of group ``data`` (``env_args`` as its JSON string)."""
        return {k: _plain(v) for k, v in self._f["data"].attrs.items()}

    def filter_keys(self) -> list[str]:
        """The names under ``mask/`` (e.g. train, valid, success)."""
        return sorted(self._f["mask"])

    def demos(self, filter_key: str | None = None) -> list[str]:
        """Demo names in index order; with ``filter_key`` only those listed in ``mask/<filter_key>``."""
        if filter_key is None:
            return list(self._names)
        if filter_key not in self._f["mask"]:
            raise KeyError(f"{self.path}: no filter key {filter_key!r}; valid: {', '.join(self.filter_keys())}")
        return sorted(self._filter(filter_key), key=_sort_key)

    def __len__(self) -> int:
        return len(self._names)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def _demo_group(self, name: str) -> h5py.Group:
        if name not in self._names:
            raise KeyError(f"{self.path}: no demo {name!r}; it has {len(self._names)} (demo_0 ..)")
        return self._f["data"][name]

    def demo_attrs(self, name: str) -> dict[str, Any]:
        """A demo's attributes as plain Python values (see ``DEMO_ATTRS``)."""
        return {k: _plain(v) for k, v in self._demo_group(name).attrs.items()}

    def demo(self, name: str, obs_keys: list[str] | None = None) -> Demo:
        """A demo read into memory; ``obs_keys`` limits the observations read (default all)."""
        g = self._demo_group(name)
        keys = list(OBS_KEYS) if obs_keys is None else obs_keys
        unknown = [k for k in keys if k not in OBS_KEYS]
        if unknown:
            raise KeyError(f"unknown observation key {unknown[0]!r}; valid: {', '.join(OBS_KEYS)}")
        return Demo(
            name=name,
            obs={k: g["obs"][k][()] for k in keys},
            actions=g["actions"][()],
            tip_targets=g["tip_targets"][()],
            rewards=g["rewards"][()],
            dones=g["dones"][()],
            phase=tuple(p.decode() for p in g["phase"][()]),
            attrs=self.demo_attrs(name),
        )

    def labels(self) -> LabelVocabulary:
        """The food, property and bowl values of every demo, sorted and unique."""
        attrs = [self._f["data"][n].attrs for n in self._names]

        def values(key: str) -> tuple[str, ...]:
            return tuple(sorted({str(_plain(a[key])) for a in attrs}))

        return LabelVocabulary(food=values("food"), property=values("property"), bowl=values("bowl"))

    # --- lifetime ----------------------------------------------------------------------------------------
    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
