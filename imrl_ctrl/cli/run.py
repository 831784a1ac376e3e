"""``imrl-run``: scooping episodes end to end, with the paper's metrics.

imrl-run --backend sim|ur [--host H] [--rtde NAME|PATH] [--move-home]
         [--policy bundled|expert|expert_anchored|PATH] [--sample] [--bowl NAME|PATH] [--food NAME|PATH] [--fill F]
         [--scoops N] [--seed S] [--realtime] [--out DIR] [--config NAME|PATH]
         [--record PATH [--overwrite]]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from imrl_ctrl.cli import output_folder
from imrl_ctrl.config import (
    ConfigError,
    RunConfig,
    load_bowl,
    load_food,
    load_robot,
    load_run,
    load_safety_choice,
    safety_json,
)
from imrl_ctrl.policy_factory import make_policy
from imrl_ctrl.recording import DemoWriter, RecordingError, RecordingPolicy, env_args
from imrl_ctrl.report import scoop_table, write_contact_sheet
from imrl_ctrl.sim.foods import SceneError
from imrl_ctrl.sim.metrics import ScoopResult, summarize
from imrl_ctrl.telemetry import Telemetry


class UsageError(Exception):
    """Bad arguments or config: one line on stderr, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="imrl-run", description="Run scooping episodes and report SUR/SFR/AFS.")
    p.add_argument(
        "--backend", choices=["sim", "ur"], help="robot backend: sim (MuJoCo) or ur (a UR over RTDE, real time)"
    )
    p.add_argument("--host", help="--backend ur: the controller's address (default: the rtde config's)")
    p.add_argument("--rtde", default="default", help="--backend ur: a name in configs/rtde/ or a YAML path")
    p.add_argument(
        "--move-home",
        action="store_true",
        help="--backend ur: start from anywhere; the first motion goes home, planned and certified by the layer",
    )
    p.add_argument(
        "--camera",
        choices=["none", "ursim"],
        help="--backend ur: a learned policy's frames (ursim: imrl-ursim's frame port on --host; default: the "
        "rtde config's)",
    )
    p.add_argument(
        "--score",
        action="store_true",
        help="--backend ur against imrl-ursim --food: score each scoop on the emulator's simulated food",
    )
    p.add_argument("--config", default="default", help="run config: a name in configs/run/ or a YAML path")
    p.add_argument(
        "--policy",
        help="'bundled' (the trained IMRL policy shipped in the package; the default), 'expert' (scripted "
        "demonstrator), 'expert_anchored' (the demonstrator scooping at the anchor the anchored policy "
        "measures) or a policy folder imrl-train wrote (OUT/bc/policy)",
    )
    p.add_argument("--sample", action="store_true", help="a learned policy samples its mixture (seeded)")
    p.add_argument("--bowl", help="bowl name in configs/bowls/ or a YAML path")
    p.add_argument("--food", help="food name in configs/foods/ or a YAML path")
    p.add_argument("--fill", type=float, help="fill fraction of the bowl's volume, in (0, 0.9]")
    p.add_argument("--scoops", type=int, help="sequential scoops from the same bowl (no refill)")
    p.add_argument("--seed", type=int, help="seed of the scene and the policy")
    p.add_argument("--realtime", action="store_true", default=None, help="pace to the wall clock")
    p.add_argument(
        "--safety",
        help="safety layer: a name in configs/safety/, a YAML path, or 'off' (validation and tracking only)",
    )
    p.add_argument("--out", type=Path, help="output folder (default runs/run-<time>)")
    p.add_argument("--no-images", action="store_true", help="skip the contact sheet (no rendering)")
    p.add_argument("--record", type=Path, help="record the run's scoops (one demo each) to this HDF5 file")
    p.add_argument("--overwrite", action="store_true", help="with --record: replace an existing file")
    return p


def open_recording(args: argparse.Namespace, cfg: RunConfig, policy_desc: str) -> DemoWriter | None:
    """The demo writer of ``--record`` (None without it); refuses an existing file unless --overwrite."""
    if args.record is None:
        if args.overwrite:
            raise UsageError("--overwrite only applies to --record PATH")
        return None
    kwargs = {
        "run": cfg.model_dump(mode="json"),
        "bowl": load_bowl(cfg.bowl).model_dump(mode="json"),
        "foods": {cfg.food: load_food(cfg.food).model_dump(mode="json")},
        "robot": load_robot(cfg.robot).model_dump(mode="json"),
        "safety": safety_json(cfg.safety),
        "render_size_px": cfg.sim.render_size_px,
        "policy": policy_desc,
        "cameras": {"eye_in_hand_rgb": "wrist_cam", "env_rgb": "env_cam"},
    }
    return DemoWriter(args.record, env_args(kwargs), overwrite=args.overwrite)


def resolve_config(args: argparse.Namespace) -> RunConfig:
    overrides: dict[str, Any] = {}
    for key, name in (
        ("policy", "policy"),
        ("bowl", "bowl"),
        ("food", "food"),
        ("fill_fraction", "fill"),
        ("scoops", "scoops"),
        ("seed", "seed"),
        ("realtime", "realtime"),
        ("backend", "backend"),
        ("safety", "safety"),
    ):
        v = getattr(args, name)
        if v is not None:
            overrides[key] = v
    return load_run(args.config, overrides)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = resolve_config(args)
        bowl, food, robot = load_bowl(cfg.bowl), load_food(cfg.food), load_robot(cfg.robot)
        load_safety_choice(cfg.safety)  # a bad safety config is a usage error, before anything runs
        policy, policy_desc = make_policy(cfg.policy, cfg.executor.policy_hz, cfg.seed, sample=args.sample)
        writer = open_recording(args, cfg, policy_desc)
    except (ConfigError, UsageError, RecordingError) as err:
        print(f"imrl-run: error: {err}", file=sys.stderr)
        return 2
    if cfg.backend == "ur":
        return _run_ur(args, cfg, bowl, food, robot, policy, policy_desc, writer)
    if args.host is not None or args.move_home or args.camera is not None or args.score:
        print("imrl-run: error: --host, --move-home, --camera and --score apply to --backend ur only", file=sys.stderr)
        return 2
    out = output_folder("imrl-run", args.out, "run")
    if out is None:
        return 2
    default = " (the default; --policy expert runs the scripted demonstrator)" if cfg.policy == "bundled" else ""
    print(f"imrl-run: backend {cfg.backend}, policy {policy_desc}{default}")
    print(
        f"imrl-run: bowl {bowl.name}, food {food.name} ({food.property}), fill {cfg.fill_fraction:.2f}, "
        f"{cfg.scoops} scoops, seed {cfg.seed}{', realtime' if cfg.realtime else ''}"
    )
    from tqdm import tqdm

    from imrl_ctrl.episode import run_scoops  # heavy imports after the arguments are checked

    telemetry = Telemetry()
    bar = tqdm(total=cfg.scoops, desc="scoops", unit="scoop", dynamic_ncols=True)
    recorder = RecordingPolicy(policy) if writer is not None else None

    def on_scoop(res: ScoopResult, sim_s: float) -> None:
        bar.set_postfix_str(f"last: {res.outcome}, {res.scooped_count} in spoon, sim {sim_s:.1f} s")
        bar.update(1)
        steps = recorder.take() if recorder is not None else None
        if writer is not None and steps is not None:
            writer.add_demo(
                steps,
                fill_fraction=cfg.fill_fraction,
                seed=cfg.seed,
                result=res,
                policy=cfg.policy,
                scoop_index=res.index,
            )

    try:
        result = run_scoops(
            cfg,
            bowl,
            food,
            robot,
            recorder or policy,
            telemetry,
            frames=not args.no_images,
            masks=recorder is not None,
            on_scoop=on_scoop,
        )
    except SceneError as err:  # a scene that cannot be built from these parameters
        bar.close()
        if writer is not None and writer.demos == 0:
            writer.path.unlink(missing_ok=True)  # nothing was recorded: leave no empty file behind
        print(f"imrl-run: error: {err}", file=sys.stderr)
        return 2
    finally:
        bar.close()
        telemetry.save(out)
    print(scoop_table(result.scoops, result.metrics))
    sheet = write_contact_sheet(result.contact_sheet, out / "contact_sheet.png")
    rate = result.sim_seconds / result.loop_wall_seconds if result.loop_wall_seconds > 0 else float("nan")
    summary = {
        "policy": policy_desc,
        "metrics": result.metrics.as_dict() if result.metrics else None,
        "scoops": [r.as_dict() for r in result.scoops],
        "executor_state": result.executor_state,
        "fault": result.fault,
        "loop": result.loop,
        "sim_seconds": result.sim_seconds,
        "wall_seconds": result.wall_seconds,
        "loop_wall_seconds": result.loop_wall_seconds,
        "sim_seconds_per_wall_second": rate,
        "particles": result.particles,
        "config": {
            "run": cfg.model_dump(mode="json"),
            "bowl": bowl.model_dump(mode="json"),
            "food": food.model_dump(mode="json"),
            "robot": robot.model_dump(mode="json"),
            "safety": safety_json(cfg.safety),
        },
        "record": {"path": str(writer.path), "demos": writer.demos, "samples": writer.samples} if writer else None,
        "files": {
            "telemetry": "telemetry.npz",
            "events": "events.jsonl",
            "contact_sheet": sheet.name if sheet else None,
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    lat = result.loop.get("lateness_ms", {})
    print(
        f"loop: {result.loop['ticks']} ticks, {result.loop['missed_deadlines']} missed deadlines, lateness p50 "
        f"{lat.get('p50', 0):.3f} / p99 {lat.get('p99', 0):.3f} / max {lat.get('max', 0):.3f} ms; "
        f"{rate:.2f} sim s per wall s"
    )
    iv = result.loop.get("interventions", {})
    print(
        f"safety ({cfg.safety}): "
        + (", ".join(f"{k} {v}" for k, v in sorted(iv.items())) + " interventions" if iv else "no intervention")
        + " (reasons in events.jsonl)"
    )
    print(f"wrote {out}/summary.json, telemetry.npz, events.jsonl" + (", contact_sheet.png" if sheet else ""))
    if writer is not None:
        print(f"recorded {writer.demos} demos ({writer.samples} samples) to {writer.path}")
    if result.fault:
        print(f"imrl-run: the run FAULTED: {result.fault}", file=sys.stderr)
        return 1
    return 0


def _run_ur(
    args: argparse.Namespace,
    cfg: RunConfig,
    bowl: Any,
    food: Any,
    robot: Any,
    policy: Any,
    policy_desc: str,
    writer: DemoWriter | None,
) -> int:
    """``--backend ur``: the policy on a UR over RTDE through the layer. Scored only with
    ``--score``, by an emulator that simulates the food (on a real robot nobody here sees it)."""
    from imrl_ctrl.backends.base import BackendError
    from imrl_ctrl.camera import CameraError
    from imrl_ctrl.config import load_rtde

    try:
        if writer is not None:
            raise UsageError("--record needs --backend sim (demos carry the simulator's ground truth)")
        rtde = load_rtde(args.rtde)
        update = {k: v for k, v in (("host", args.host), ("camera", args.camera)) if v is not None}
        rtde = rtde.model_copy(update=update)
        if policy.needs_frames and rtde.camera == "none":
            raise UsageError(
                f"policy {cfg.policy!r} needs camera frames: --camera ursim takes them from imrl-ursim's frame port; "
                "a real robot needs a camera source (imrl_ctrl/camera.py; none for a RealSense is written yet), "
                "or use --policy expert"
            )
    except (ConfigError, UsageError) as err:
        print(f"imrl-run: error: {err}", file=sys.stderr)
        return 2
    out = output_folder("imrl-run", args.out, "run")
    if out is None:
        return 2
    from imrl_ctrl.ur_session import UrRun, run_sensors, run_ur_scoops

    cfg = cfg.model_copy(update={"realtime": True})
    frames = f", frames from {rtde.camera}" if policy.needs_frames else ""
    print(
        f"imrl-run: backend ur at {rtde.host} (servoJ {rtde.servo_hz} Hz), policy {policy_desc}, {cfg.scoops} scoops"
        f"{frames}{', scored by the emulator' if args.score else ''}"
    )
    telemetry = Telemetry()
    try:
        with run_sensors(rtde, frames=policy.needs_frames, score=args.score) as (cameras, judge):
            run: UrRun = run_ur_scoops(
                cfg, rtde, bowl, food, robot, policy, telemetry, move_home=args.move_home, cameras=cameras, judge=judge
            )
    except (BackendError, CameraError, OSError, RuntimeError) as err:
        print(f"imrl-run: error: {err}", file=sys.stderr)
        return 1
    finally:
        telemetry.save(out)
    metrics = summarize(run.results) if run.results else None
    if run.results:
        print(scoop_table(run.results, metrics))
    summary = {
        "backend": "ur",
        "host": rtde.host,
        "policy": policy_desc,
        "scoops_run": run.scoops,
        "metrics": metrics.as_dict() if metrics else None,
        "scoops": [r.as_dict() for r in run.results],
        "executor_state": run.executor_state,
        "fault": run.fault,
        "wall_seconds": run.wall_seconds,
        "connect_seconds": run.connect_seconds,
        "frame_age_ms": _ages_ms(run.frame_ages_s),
        "config": {"run": cfg.model_dump(mode="json"), "rtde": rtde.model_dump(mode="json")},
        "files": {"telemetry": "telemetry.npz", "events": "events.jsonl"},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        f"{run.scoops} scoops run, executor {run.executor_state}; wrote {out}/summary.json, telemetry.npz, events.jsonl"
    )
    if run.fault:
        print(f"imrl-run: the run FAULTED: {run.fault}", file=sys.stderr)
        return 1
    return 0


def _ages_ms(ages: list[tuple[float, float]]) -> dict[str, Any] | None:
    """Percentiles of the wrist and environment frames' ages when the policy saw them [ms]."""
    if not ages:
        return None
    import numpy as np

    a = np.asarray(ages) * 1e3
    return {
        cam: {"p50": float(np.percentile(a[:, j], 50)), "p99": float(np.percentile(a[:, j], 99)), "n": len(a)}
        for j, cam in enumerate(("wrist", "env"))
    }


if __name__ == "__main__":
    sys.exit(main())
