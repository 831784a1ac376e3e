"""``imrl-train``: train a policy stage from a YAML config.

imrl-train --stage representation CONFIG [--out DIR] [--resume] [--smoke] [--set KEY=VALUE ...]

``--set`` overrides one field by its dotted path, the value read as YAML
(``--set losses.triplet.enabled=false --set optim.epochs=3``).
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path
from typing import Any

import yaml

from imrl_ctrl.config import CONFIG_ROOT, ConfigError, parse_model, read_yaml

# --smoke: the whole pipeline, end to end, in about 2 minutes on this project's 2-core machine
SMOKE: dict[str, Any] = {
    "encoder.input_size_px": 64,
    "optim.epochs": 2,
    "optim.steps_per_epoch": 6,
    "optim.images_per_property": 4,
    "optim.sequences_per_batch": 2,
}


def smoke_data(out: Path) -> dict[str, Any]:
    """--smoke renders its own tiny data into OUT/smoke_data (reused when there): the smoke food
    images (imrl-food-images --smoke) and 3 demonstrations (imrl-record --smoke)."""
    from imrl_ctrl.cli.food_images import main as food_images_main
    from imrl_ctrl.cli.record import main as record_main

    d = out / "smoke_data"
    images, demos = d / "food_images.hdf5", d / "demos.hdf5"
    for path, make in ((images, food_images_main), (demos, record_main)):
        if not path.exists():
            print(f"imrl-train: --smoke: rendering {path}")
            if make(["--smoke", "--out", str(path)]) != 0:
                raise ConfigError(f"--smoke could not render {path} (see the message above)")
    return {"data.food_images": str(images), "data.demos": str(demos), "data.real_photos_csv": None}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-train", description="Train an IMRL policy stage.")
    p.add_argument("--stage", choices=["representation"], required=True, help="which stage to train")
    p.add_argument("config", nargs="?", default=None,
                   help="YAML config (default configs/policy/<stage>.yaml) or a name in configs/policy/")
    p.add_argument("--out", type=Path, help="output folder (default runs/<stage>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    p.add_argument("--smoke", action="store_true", help="a tiny run of the whole pipeline (about 2 minutes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    return p


def _resolve_config_path(stage: str, config: str | None) -> Path:
    if config is None:
        return CONFIG_ROOT / "policy" / f"{stage}.yaml"
    p = Path(config)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return CONFIG_ROOT / "policy" / f"{config}.yaml"


def apply_overrides(data: dict[str, Any], pairs: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``data`` with each dotted key set (intermediate mappings created)."""
    out: dict[str, Any] = yaml.safe_load(yaml.safe_dump(data)) or {}
    for key, value in pairs.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {key}: {part!r} is not a section")
            node = child
        node[parts[-1]] = value
    return out


def parse_sets(items: list[str]) -> dict[str, Any]:
    pairs: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set optim.epochs=3")
        try:
            pairs[key] = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError(f"--set {item!r}: the value is not valid YAML") from None
    return pairs


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from policies.config import RepresentationTrainConfig

    path = _resolve_config_path(args.stage, args.config)
    out = args.out or Path("runs") / datetime.datetime.now().strftime(f"{args.stage}-%Y%m%d-%H%M%S")
    try:
        if not path.is_file():
            raise ConfigError(f"config {path} does not exist; shipped: configs/policy/{args.stage}.yaml")
        data = read_yaml(path)[1] or {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of keys to values")
        sets = parse_sets(args.set)
        data = apply_overrides(data, {**SMOKE, **smoke_data(out), **sets} if args.smoke else sets)
        cfg = parse_model(RepresentationTrainConfig, data, str(path))
    except ConfigError as err:
        print(f"imrl-train: error: {err}", file=sys.stderr)
        return 2
    from policies.checkpoint import CheckpointError
    from policies.data import DataError
    from policies.encoders import EncoderWeightsError
    from policies.train import train_representation

    print(f"imrl-train: stage {args.stage}, config {path}{' (smoke)' if args.smoke else ''} -> {out}")
    try:
        res = train_representation(cfg, out, resume=args.resume)
    except (DataError, CheckpointError, EncoderWeightsError) as err:
        print(f"imrl-train: error: {err}", file=sys.stderr)
        return 2
    last = res.history[-1] if res.history else {}
    held = {k.removeprefix("heldout_"): v for k, v in last.items() if k.startswith("heldout_")}
    print(f"trained {len(res.history)} epochs in {res.seconds:.0f} s; held-out: "
          + ", ".join(f"{k} {v:.3f}" for k, v in held.items()))
    print(f"wrote {out}/metrics.csv, summary.json, checkpoints/last/ (safetensors + JSON)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
