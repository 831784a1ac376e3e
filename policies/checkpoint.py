"""Checkpoints without pickle: tensors in safetensors, everything else in JSON.

A checkpoint is a folder::

    model.safetensors      the model's state_dict
    optimizer.safetensors  the optimizer's per-parameter state (resuming only)
    checkpoint.json        {"format", "config", "meta", "optimizer": param_groups + which state keys}

``load_tensors`` never unpickles anything (safetensors holds raw tensors), so a checkpoint from
someone else cannot run code.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

FORMAT = "imrl-checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint folder is missing, incomplete or for another model; the message says which."""


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _save_tensors(tensors: dict[str, torch.Tensor], path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp))
    os.replace(tmp, path)


def save_checkpoint(
    folder: str | Path,
    model: torch.nn.Module,
    config: dict[str, Any],
    meta: dict[str, Any],
    optimizer: torch.optim.Optimizer | None = None,
    *,
    dtype: torch.dtype | None = None,
) -> Path:
    """Write (or replace) a checkpoint folder; each file is written then renamed, so a crash
    mid-save leaves the previous complete file. ``dtype``: store floating tensors at this precision
    (torch.float16 halves the file; ``load_model_state(..., cast=True)`` reads it back)."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    state = dict(model.state_dict())
    if dtype is not None:
        state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
    _save_tensors(state, out / "model.safetensors")
    doc: dict[str, Any] = {"format": FORMAT, "config": config, "meta": meta}
    if optimizer is not None:
        sd = optimizer.state_dict()
        tensors: dict[str, torch.Tensor] = {}
        scalars: dict[str, dict[str, Any]] = {}
        for pid, st in sd["state"].items():
            for k, v in st.items():
                if isinstance(v, torch.Tensor):
                    tensors[f"{pid}.{k}"] = v
                else:
                    scalars.setdefault(str(pid), {})[k] = v
        _save_tensors(tensors, out / "optimizer.safetensors")
        doc["optimizer"] = {"param_groups": sd["param_groups"], "scalars": scalars, "keys": sorted(tensors)}
    _atomic_write_text(out / "checkpoint.json", json.dumps(doc, indent=2))
    return out


def read_checkpoint(folder: str | Path) -> dict[str, Any]:
    """The checkpoint's JSON document (format, config, meta, optimizer)."""
    p = Path(folder)
    doc_path = p / "checkpoint.json"
    if not doc_path.is_file() or not (p / "model.safetensors").is_file():
        raise CheckpointError(
            f"{p} is not a checkpoint folder (needs checkpoint.json and model.safetensors); "
            "pass the folder imrl-train wrote (e.g. runs/repr/checkpoints/last)"
        )
    try:
        doc: dict[str, Any] = json.loads(doc_path.read_text())
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{doc_path}: not valid JSON ({err})") from None
    if doc.get("format") != FORMAT:
        raise CheckpointError(f"{doc_path}: format {doc.get('format')!r}, expected {FORMAT!r}")
    return doc


def load_model_state(folder: str | Path, model: torch.nn.Module, *, cast: bool = False) -> None:
    """Load model.safetensors into ``model``; every key and shape must match. ``cast``: floating
    tensors stored at another precision (fp16 storage) are converted to the model's dtype."""
    p = Path(folder) / "model.safetensors"
    state = load_file(str(p))
    own = model.state_dict()
    missing, extra = sorted(set(own) - set(state)), sorted(set(state) - set(own))
    wrong = [k for k in set(own) & set(state) if own[k].shape != state[k].shape]
    if missing or extra or wrong:
        raise CheckpointError(
            f"{p} does not fit this model: missing {missing[:5]}, unexpected {extra[:5]}, wrong shape {wrong[:5]} "
            "(was it written with another encoder or config?)"
        )
    if cast:
        state = {k: v.to(own[k].dtype) if v.is_floating_point() else v for k, v in state.items()}
    model.load_state_dict(state)


def load_optimizer_state(folder: str | Path, optimizer: torch.optim.Optimizer, doc: dict[str, Any]) -> None:
    """Restore the optimizer saved by ``save_checkpoint``."""
    spec = doc.get("optimizer")
    p = Path(folder) / "optimizer.safetensors"
    if spec is None or not p.is_file():
        raise CheckpointError(f"{folder} holds no optimizer state; it cannot be resumed (start a new run)")
    tensors = load_file(str(p))
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    for pid, sc in spec["scalars"].items():
        state.setdefault(int(pid), {}).update(sc)
    optimizer.load_state_dict({"state": state, "param_groups": spec["param_groups"]})
