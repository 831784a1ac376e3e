"""``imrl-train``: train the IMRL policy, or one of its stages, from a YAML config.

imrl-train [CONFIG] [--stage all|representation|bc|vis] [--out DIR] [--resume] [--smoke]
           [--set KEY=VALUE ...] [--export DIR [--overwrite]]

``--stage all`` (the default, config configs/policy/imrl.yaml) trains the representation into
OUT/representation, then behaviour cloning on it into OUT/bc; the deployable policy is
OUT/bc/policy, and ``--export DIR`` copies it there (how the bundled policy is made).
``--stage representation`` takes a flat representation config (configs/policy/representation.yaml,
or the ``representation`` section of a combined one) and writes into OUT; ``--stage bc`` needs
``bc.representation_checkpoint``. ``--stage vis`` fits the Vis baseline (``policies.primitive``) on
the BC stage's demos (``bc.data``) in its anchor frame (``bc.model.anchor_z``, ``anchor_heading``):
OUT/policy, a checkpoint.json that ``--policy`` takes as it takes a BC policy.

``--set`` overrides one field by its dotted path, the value read as YAML
(``--set representation.optim.epochs=3 --set bc.optim.q_noise_rad=0.05``; for a flat
representation config ``--set losses.triplet.enabled=false``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from imrl_ctrl.config import CONFIG_ROOT, YAML_SUFFIXES, ConfigError, parse_model, read_yaml
from imrl_ctrl.provenance import config_inputs, require_same_inputs, write_inputs

#: --smoke: the whole pipeline, end to end, in a few minutes on this project's 2-core machine
SMOKE: dict[str, Any] = {
    "encoder.input_size_px": 64,
    "optim.epochs": 2,
    "optim.steps_per_epoch": 6,
    "optim.images_per_property": 4,
    "optim.sequences_per_batch": 2,
}
SMOKE_BC: dict[str, Any] = {"optim.epochs": 3, "optim.eval_every": 1, "data.success_only": False}


def smoke_data(out: Path) -> dict[str, Any]:
    """--smoke renders its own tiny data into OUT/smoke_data (reused when there): the smoke food
    images (imrl-food-images --smoke) and 3 demonstrations (imrl-record --smoke)."""
    # torchvision must be loaded before MuJoCo's EGL context is created in this process: loaded
    # after it (for training, once the data was rendered) it crashed the process (SIGSEGV)
    import policies.encoders  # noqa: F401  (imports torchvision)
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


COMBINED_KEYS = ("representation", "bc")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-train", description="Train the IMRL policy (representation, then BC).")
    p.add_argument("--stage", choices=["all", "representation", "bc", "vis"], default="all",
                   help="which stage(s) to train; vis: the Vis baseline's primitive from bc.data's demos")
    p.add_argument(
        "config",
        nargs="?",
        default=None,
        help="YAML config or a name in configs/policy/ (default: imrl for all/bc, representation for "
        "--stage representation)",
    )
    p.add_argument("--out", type=Path, help="output folder (default runs/<stage>-<time>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the representation checkpoint in --out; a finished BC stage is kept",
    )
    p.add_argument("--smoke", action="store_true", help="a tiny run of the whole pipeline (a few minutes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config field")
    p.add_argument("--export", type=Path, metavar="DIR", help="copy the trained policy folder to DIR")
    p.add_argument("--overwrite", action="store_true", help="with --export: replace a policy already in DIR")
    return p


def _resolve_config_path(stage: str, config: str | None) -> Path:
    if config is None:
        return CONFIG_ROOT / "policy" / ("representation.yaml" if stage == "representation" else "imrl.yaml")
    p = Path(config)
    if p.suffix in YAML_SUFFIXES or p.exists():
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


def _prefixed(prefix: str, pairs: dict[str, Any]) -> dict[str, Any]:
    return {f"{prefix}.{k}": v for k, v in pairs.items()}


def load_config(args: argparse.Namespace, out: Path) -> tuple[Path, Any]:
    """The parsed config of this run: a RepresentationTrainConfig (--stage representation) or a
    PolicyTrainConfig; --smoke and --set applied."""
    from policies.config import PolicyTrainConfig, RepresentationTrainConfig

    path = _resolve_config_path(args.stage, args.config)
    if not path.is_file():
        raise ConfigError(f"config {path} does not exist; shipped: configs/policy/imrl.yaml, representation.yaml")
    data = read_yaml(path)[1] or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys to values")
    combined = any(k in data for k in COMBINED_KEYS)
    if args.stage == "representation" and combined:
        data = data.get("representation") or {}
        combined = False
    if args.stage != "representation" and not combined:
        raise ConfigError(
            f"{path} is a representation-only config; --stage {args.stage} needs sections 'representation' and "
            "'bc' (configs/policy/imrl.yaml), or pass --stage representation"
        )
    sets = parse_sets(args.set)
    if args.smoke:
        smoke = {**SMOKE, **smoke_data(out)}
        if combined:
            demos = smoke["data.demos"]
            smoke = {**_prefixed("representation", smoke), **_prefixed("bc", SMOKE_BC), "bc.data.demos": demos}
        sets = {**smoke, **sets}
    data = apply_overrides(data, sets)
    model = PolicyTrainConfig if combined else RepresentationTrainConfig
    return path, parse_model(model, data, str(path))


def run_inputs(argv: list[str]) -> list[Path]:
    """The data files ``imrl-train ARGV`` would read (its config parsed, nothing trained)."""
    args = build_parser().parse_args(argv)
    return config_inputs(load_config(args, args.out)[1], args.stage)


def export_policy(src: Path, dst: Path, overwrite: bool) -> None:
    """Copy a policy folder (model.safetensors + checkpoint.json) to ``dst``."""
    if (dst / "checkpoint.json").exists() and not overwrite:
        raise ConfigError(f"--export {dst}: a policy is already there; pass --overwrite to replace it")
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("model.safetensors", "checkpoint.json"):
        shutil.copy2(src / name, dst / name)


def _train_representation(cfg: Any, out: Path, resume: bool) -> None:
    from policies.train import train_representation

    res = train_representation(cfg, out, resume=resume)
    last = res.history[-1] if res.history else {}
    held = {k.removeprefix("heldout_"): v for k, v in last.items() if k.startswith("heldout_")}
    print(
        f"trained {len(res.history)} epochs in {res.seconds:.0f} s; held-out: "
        + ", ".join(f"{k} {v:.3f}" for k, v in held.items())
    )
    print(f"wrote {out}/metrics.csv, summary.json, checkpoints/last/ (safetensors + JSON)")


def _train_bc(cfg: Any, rep_ckpt: Path, out: Path, resume: bool) -> Path:
    from policies.bc_train import train_bc
    from policies.train import load_trained

    policy = out / "policy"
    if resume and (policy / "checkpoint.json").exists():
        print(f"imrl-train: {policy} is already trained; kept (--resume)")
        return policy
    rep, rep_cfg, doc = load_trained(rep_ckpt)
    res = train_bc(cfg, rep, rep_cfg, list(doc["config"]["foods"]), out, representation_source=str(rep_ckpt))
    size = (policy / "model.safetensors").stat().st_size / 1e6
    print(f"BC trained in {res.seconds:.0f} s; wrote {out}/metrics.csv, summary.json, policy/ ({size:.1f} MB)")
    return policy


def _fit_vis(cfg: Any, out: Path) -> Path:
    """The Vis baseline (``policies.primitive``) from the BC stage's demos and anchor frame: OUT/policy."""
    from policies.bc_train import demo_names
    from policies.demos import DemoFile
    from policies.primitive import fit_primitive

    with DemoFile(cfg.data.demos) as f:
        names = demo_names(f, cfg.data.train_filter, cfg.data.success_only)
    prim = fit_primitive(cfg.data.demos, names, anchor_z=cfg.model.anchor_z, heading=cfg.model.anchor_heading)
    # the same run-time floor bound as the anchored policy of this config (the comparison's bowl bounds)
    prim = dataclasses.replace(prim, thin_food_submersion_m=cfg.model.thin_food_submersion_m,
                               thin_food_floor_m=cfg.model.thin_food_floor_m)
    policy = out / "policy"
    prim.save(policy, meta={"demos_file": str(cfg.data.demos), "created": datetime.datetime.now().isoformat()})
    print(f"Vis primitive: {prim.offsets.shape[0]} steps, the median of {len(prim.demos)} of {len(names)} demos; "
          f"wrote {policy}/checkpoint.json")
    return policy


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out or Path("runs") / datetime.datetime.now().strftime(f"{args.stage}-%Y%m%d-%H%M%S")
    try:
        if args.export is not None and args.stage in ("representation", "vis"):
            raise ConfigError("--export copies a trained BC policy: it needs --stage all or bc")
        if args.overwrite and args.export is None:
            raise ConfigError("--overwrite only applies to --export DIR")
        path, cfg = load_config(args, out)
        if args.stage == "bc" and cfg.bc.representation_checkpoint is None:
            raise ConfigError(
                "--stage bc needs a representation: --set bc.representation_checkpoint=FOLDER "
                "(e.g. runs/imrl/representation/checkpoints/last)"
            )
        inputs = config_inputs(cfg, args.stage)
        if args.resume:
            require_same_inputs(out, inputs, "--resume:")
        write_inputs(out, inputs)
    except ConfigError as err:
        print(f"imrl-train: error: {err}", file=sys.stderr)
        return 2
    from policies.checkpoint import CheckpointError
    from policies.data import DataError
    from policies.demos import DemoFormatError
    from policies.encoders import EncoderWeightsError
    from policies.primitive import PrimitiveError

    print(f"imrl-train: stage {args.stage}, config {path}{' (smoke)' if args.smoke else ''} -> {out}")
    t0 = time.perf_counter()
    try:
        if args.stage == "representation":
            _train_representation(cfg, out, args.resume)
            return 0
        times: dict[str, float] = {}
        if args.stage == "vis":
            policy = _fit_vis(cfg.bc, out)
            times["vis_s"] = time.perf_counter() - t0
        else:
            if args.stage == "all":
                _train_representation(cfg.representation, out / "representation", args.resume)
                times["representation_s"] = time.perf_counter() - t0
                rep_ckpt, bc_out = out / "representation" / "checkpoints" / "last", out / "bc"
            else:
                rep_ckpt, bc_out = Path(cfg.bc.representation_checkpoint), out
            t1 = time.perf_counter()
            policy = _train_bc(cfg.bc, rep_ckpt, bc_out, args.resume)
            times["bc_s"] = time.perf_counter() - t1
        times["total_s"] = time.perf_counter() - t0
        if args.export is not None:
            export_policy(policy, args.export, args.overwrite)
            print(f"exported the policy to {args.export}")
    except (DataError, CheckpointError, EncoderWeightsError, DemoFormatError, PrimitiveError, FileNotFoundError,
            ConfigError) as err:
        print(f"imrl-train: error: {err}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_times.json").write_text(json.dumps(times, indent=2))
    print(
        "imrl-train: done in "
        + ", ".join(f"{k.removesuffix('_s')} {v:.0f} s" for k, v in times.items())
        + f"; the policy: {policy} (imrl-run --policy {policy})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
