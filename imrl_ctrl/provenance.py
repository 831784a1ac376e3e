"""Which data files a training run read: ``OUT/inputs.json``, written by ``imrl-train``.

A run folder records, for every data file its config names (the demos, the food images, a real
photos CSV), the path, its size and its SHA-256 as they were when training started. ``imrl-train
--resume`` and ``imrl-sweep`` (which keeps finished runs) compare them with the files as they are
now, so a run trained on an earlier recording is never kept or resumed (nor evaluated by the
sweep) as if it were trained on today's: they stop with a ConfigError that names the file and the
folder to move away.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from imrl_ctrl.config import ConfigError

INPUTS_FILE = "inputs.json"
FORMAT = "imrl-inputs/1"
_CHUNK = 1 << 22
#: (resolved path, size, mtime) -> SHA-256: a sweep hashes each data file once per process
_DIGESTS: dict[tuple[str, int, int], str] = {}


def file_digest(path: Path) -> dict[str, Any]:
    """``{"path", "bytes", "sha256"}`` of a file (cached per path, size and mtime in this process)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _DIGESTS:
        h = hashlib.sha256()
        with path.open("rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
        _DIGESTS[key] = h.hexdigest()
    return {"path": str(path), "bytes": st.st_size, "sha256": _DIGESTS[key]}


def config_inputs(cfg: Any, stage: str) -> list[Path]:
    """The data files a parsed imrl-train config of ``stage`` reads (that exist; a missing one is
    imrl-train's own error to report)."""
    paths: list[str | None] = []
    if stage == "representation":
        paths += [cfg.data.food_images, cfg.data.demos, cfg.data.real_photos_csv]
    else:
        if stage == "all":
            rep = cfg.representation.data
            paths += [rep.food_images, rep.demos, rep.real_photos_csv]
        paths.append(cfg.bc.data.demos)
    seen: list[Path] = []
    for p in paths:
        if p and Path(p).is_file() and Path(p) not in seen:
            seen.append(Path(p))
    return seen


def write_inputs(out: Path, files: list[Path]) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / INPUTS_FILE
    doc = {"format": FORMAT, "files": [file_digest(p) for p in files]}
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return path


def recorded_inputs(folder: Path) -> list[dict[str, Any]] | None:
    """The files a run folder recorded, or None for a folder without ``inputs.json`` (a run trained
    before it was written: which data it read cannot be told)."""
    path = folder / INPUTS_FILE
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        files = doc["files"]
        if doc.get("format") != FORMAT or not isinstance(files, list):
            raise ValueError(f"format {doc.get('format')!r}")
        return [dict(f) for f in files]
    except (ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"{path} is not a readable {FORMAT} record ({err}); move {folder} away to retrain") from None


def changed_inputs(folder: Path, files: list[Path]) -> list[str]:
    """What differs between the inputs the run in ``folder`` recorded and ``files``, the data its
    config reads now: one line per file that is missing, new to the config, or changed in content
    (empty when all match, or when the folder recorded none)."""
    rec = recorded_inputs(folder)
    if rec is None:
        return []
    out = []
    now = {str(p): p for p in files}
    for f in rec:
        p = Path(f["path"])
        if str(p) not in now:
            out.append(f"it read {p}, which its config no longer names")
        elif not p.is_file():
            out.append(f"{p} (read by the run) no longer exists")
        elif (d := file_digest(p))["sha256"] != f["sha256"]:
            out.append(
                f"{p} has changed since the run read it ({f['bytes']} bytes, sha256 {f['sha256'][:12]}; "
                f"now {d['bytes']} bytes, sha256 {d['sha256'][:12]})"
            )
    out += [f"its config now also reads {p}" for p in now if p not in {f["path"] for f in rec}]
    return out


def require_same_inputs(folder: Path, files: list[Path], what: str) -> None:
    """ConfigError when the run in ``folder`` read other data than ``files`` are now (changed_inputs)."""
    changed = changed_inputs(folder, files)
    if changed:
        raise ConfigError(
            f"{what} {folder} was trained on other data: {'; '.join(changed)}. Its results would not be "
            f"this data's: move {folder} away (or use another --out) to train it again"
        )
