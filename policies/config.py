"""Configs of the learning side (configs/policy/*.yaml): pydantic models, unknown keys rejected.

``policies`` cannot import ``imrl_ctrl``: the YAML is read by the command (``imrl-train``), which
hands the parsed mapping to ``RepresentationTrainConfig.model_validate``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

EncoderKind = Literal[
    "efficientnet_lite0",
    "resnet18",
    "resnet50",
    "dinov2_vits14",
    "dinov2_vitb14",
    "dinov2_vitl14",
    "dinov2_vits14_reg",
    "dinov2_vitb14_reg",
    "dinov2_vitl14_reg",
    "small_cnn",
]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class EncoderConfig(_Strict):
    kind: EncoderKind = "efficientnet_lite0"
    weights_path: str | None = Field(default=None, description="weights of resnet18/50 or a dinov2 kind (a local file)")
    fine_tune: bool = True
    input_size_px: int = Field(default=96, ge=32, le=512)


class LossTerm(_Strict):
    enabled: bool = True
    weight: float = Field(default=1.0, ge=0.0)


class TripletTerm(LossTerm):
    margin: float = Field(default=0.2, gt=0.0, description="alpha, on L2-normalised embeddings")
    mining: Literal["batch_hard", "batch_all"] = "batch_hard"


class LossesConfig(_Strict):
    """lambda_CE L_CE + lambda_tri L_tri + lambda_temp L_temp + lambda_full L_full; each switchable."""

    ce: LossTerm = LossTerm()
    triplet: TripletTerm = TripletTerm()
    temporal: LossTerm = LossTerm()
    fullness: LossTerm = LossTerm()


class ModelConfig(_Strict):
    z_vp_dim: int = Field(default=64, ge=2, le=1024, description="visual-physical embedding")
    z_u_dim: int = Field(default=32, ge=2, le=1024, description="temporal-dynamics embedding")
    temporal_frames: int = Field(default=4, ge=2, le=16, description="N frames shuffled per sequence")


class AugmentConfig(_Strict):
    """The paper's augmentations: random centre crop, horizontal flip, colour jitter, Gaussian blur."""

    crop_scale: tuple[float, float] = (0.75, 1.0)
    hflip: float = Field(default=0.5, ge=0.0, le=1.0)
    brightness: float = Field(default=0.3, ge=0.0)
    contrast: float = Field(default=0.3, ge=0.0)
    saturation: float = Field(default=0.2, ge=0.0)
    hue: float = Field(default=0.02, ge=0.0, le=0.5)
    blur_p: float = Field(default=0.3, ge=0.0, le=1.0)
    blur_sigma: tuple[float, float] = (0.1, 1.5)
    channel_gain: float = Field(
        default=0.0, ge=0.0, lt=1.0,
        description="each colour channel scaled by its own draw in [1 - g, 1 + g]: a tint (another bowl's colour)",
    )
    shift_px: int = Field(
        default=0, ge=0, le=32,
        description="a random shift of up to this many pixels each way (edge pixels repeated), before the crop",
    )


class DataConfig(_Strict):
    food_images: str | None = Field(default="data/food_images.hdf5", description="imrl-food-images output")
    demos: str | None = Field(default="data/demos.hdf5", description="imrl-record output (temporal loss)")
    real_photos_csv: str | None = Field(default=None, description="CSV file,food_type,property,fullness")
    real_photos_heldout_fraction: float = Field(default=0.2, ge=0.0, lt=1.0)


class OptimConfig(_Strict):
    epochs: int = Field(
        default=8, ge=0, le=10_000,
        description="0: no representation learning (the pretrained encoder, the z heads as initialised): the "
        "paper's pretrained-feature-extractor baselines",
    )
    steps_per_epoch: int | None = Field(default=None, ge=1, description="default: one pass over the images")
    properties_per_batch: int = Field(default=4, ge=2, description="P of the P x K batch sampler")
    images_per_property: int = Field(default=8, ge=2, description="K of the P x K batch sampler")
    sequences_per_batch: int = Field(default=4, ge=1, description="temporal sequences per step")
    lr: float = Field(default=3e-4, gt=0.0)
    encoder_lr_scale: float = Field(default=0.3, gt=0.0, description="a pretrained backbone learns slower")
    weight_decay: float = Field(default=1e-4, ge=0.0)
    seed: int = 0
    threads: int = Field(default=1, ge=1, description="torch threads (2 ran 2-20x slower on the shared box)")


class RepresentationTrainConfig(_Strict):
    """``imrl-train --stage representation CONFIG``."""

    encoder: EncoderConfig = EncoderConfig()
    model: ModelConfig = ModelConfig()
    losses: LossesConfig = LossesConfig()
    augment: AugmentConfig = AugmentConfig()
    data: DataConfig = DataConfig()
    optim: OptimConfig = OptimConfig()


class BCModelConfig(_Strict):
    """The BC network on z: inputs, mixture head and when it says done."""

    frames: int = Field(default=2, ge=1, le=16, description="k: eye-in-hand frames and joint states per input")
    hidden: tuple[int, ...] = Field(default=(512, 512), min_length=1, description="MLP widths")
    modes: int = Field(default=5, ge=1, le=64, description="Gaussian mixture components (robomimic: 5)")
    min_std: float = Field(default=1e-4, gt=0.0, description="std floor, in normalised action units (robomimic)")
    action: Literal["delta", "absolute", "anchored"] = Field(
        default="absolute",
        description="absolute: the mixture is over the next joint target; delta: over (target - q); anchored: over "
        "the spoon tip's next pose (x, y, z, pitch, yaw) relative to the scoop point measured by the RGB-D "
        "environment camera, turned into joint targets by IK",
    )
    time_input: bool = Field(default=True, description="feed the time since the scoop's first step")
    absolute_inputs: bool = Field(
        default=True,
        description="feed the joint positions and the image-space scoop point; an anchored policy can leave them "
        "out (false): it sees the tip's pose relative to the anchor, and those two place the scoop in the "
        "demos' bowl",
    )
    scoop_point_input: bool = Field(
        default=True,
        description="with absolute_inputs: feed the image-space scoop point (IMRL's interior-point search); false: "
        "the network sees only the camera frames and the joint positions (the SCONE-like RGB-only baseline)",
    )
    anchor_heading: bool = Field(
        default=False,
        description="an anchored policy's frame turns with the scoop's heading, measured with the anchor (the drag "
        "through the most food): tip offsets along and across it, yaw relative to it; false: the base "
        "frame's axes and the absolute yaw",
    )
    anchor_z: Literal["surface", "floor"] = Field(
        default="surface",
        description="an anchored policy's heights: surface: relative to the scoop point on the food, with the rim's "
        "height over it as an input; floor: relative to the bowl's estimated floor, with the food's height over the "
        "floor as the input (the demonstrated dive ends a few mm over the floor however deep the food lies, and a "
        "bowl's rim says nothing about that in another bowl)",
    )
    room_scale: bool = Field(
        default=False,
        description="an anchored policy's scoop is scaled horizontally by the room ahead of the anchor along the "
        "heading (to the wall clearance) over the demos' median room, never larger and at least half, in training "
        "(each demo by its own room) and at run time; false: by the bowl's radius over the demos' at run time only. "
        "The demonstrated drag runs to about that room, so a network's drag sized for the demos' bowl stalls at the "
        "wall clamp of a small one",
    )
    lowest_input: bool = Field(
        default=False,
        description="an anchored policy also sees the lowest the tip has been this scoop (its height relative to the "
        "anchor): the pose before the dive and the pose held after the lift look alike, and only this says which",
    )
    reference_scoop: bool = Field(
        default=False,
        description="an anchored policy's mixture is over the offset of the next tip pose from a reference scoop "
        "at the same step: the training demos' median scoop in the anchor's frame (``policies.primitive``, what the "
        "Vis baseline replays), which it also sees as an input; the network learns the corrections. false: over the "
        "tip pose relative to the anchor itself",
    )
    residual_bound_m: float | None = Field(
        default=None,
        ge=0.0,
        description="with reference_scoop: at run time the offset from the reference scoop is clipped to this in "
        "each of x, y and z [m] (a residual policy: 0 replays the reference, what the Vis baseline does); null: "
        "no bound",
    )
    residual_bound_rad: float | None = Field(
        default=None,
        ge=0.0,
        description="with reference_scoop: the same for the pitch and yaw offsets [rad]; null: no bound",
    )
    reference_timing: bool = Field(
        default=False,
        description="with reference_scoop: the scoop is done when the reference ends (its steps), not when the "
        "progress head says so",
    )
    reference_wait_m: float | None = Field(
        default=None,
        gt=0.0,
        description="with reference_scoop: at run time the reference scoop moves on to its next step only where the "
        "measured tip came within this of the last tip target [m]; farther (the safety layer braked, a bound held "
        "the spoon) it waits, so a scoop held up is not cut short by the reference's clock (the demos always "
        "tracked it), for at most 5 policy steps in a row (a target the layer keeps refusing is not reached by asking "
        "again). The scoop still ends after max_steps at the latest. null: one reference step per policy step",
    )
    back_corner_clearance_m: float | None = Field(
        default=None,
        ge=0.0,
        description="an anchored policy's run-time wall bound also keeps the dish's back corners (its half width and "
        "2 mm to each side of the back's centre) this far inside the estimated wall where the back is below the "
        "rim's margin [m]; null: only the back's centre (10 mm) and the tip. In a Quickstart scoop near the wall "
        "the centre was 12 mm inside and a corner 2.7 mm, and the safety layer braked the spoon 63 times",
    )
    thin_food_submersion_m: float | None = Field(
        default=None,
        gt=0.0,
        description="an anchored policy's run-time floor bound follows the food measured at the anchor: where it is "
        "thinner than the bound (10 mm) plus this over the estimated floor, the bound comes down so the dish may go "
        "this far under the measured surface, to thin_food_floor_m at the lowest [m]. A meal's last layers are "
        "10-15 mm deep, and a constant 10 mm bound holds the drag 0-5 mm under their surface; the demos dive to "
        "about floor + 8 mm. null: the constant bound",
    )
    level_rim_over_floor_m: float | None = Field(
        default=None,
        gt=0.0,
        lt=0.3,
        description="with anchor_z: surface, the level input is this minus the food's measured height over the "
        "estimated floor, instead of the rim's measured height over the food: the rim gap a bowl whose rim stands "
        "this high over its floor would show (the demos' white bowl: 0.062). The demos come from one bowl, so "
        "there the rim gap only ever said how deep the food is, and in a deeper or shallower bowl the measured gap "
        "says it wrong. Applied in training and at run time; where no food is found, the stored default level. "
        "null: the measured rim gap",
    )
    thin_food_floor_m: float = Field(
        default=0.007,
        ge=0.0,
        le=0.010,
        description="with thin_food_submersion_m: the lowest the floor bound comes down to over the estimated floor "
        "[m] (7 mm for every scoop, the lowest constant bound tried, cost 2 of 15 Quickstart scoops to the safety "
        "layer's brakes at the floor)",
    )
    reference_bins: int = Field(
        default=1,
        ge=1,
        description="with reference_scoop: the training demos are split by how full the bowl is where they scoop "
        "(the food's height over the estimated floor at the anchor) into this many groups of equal count, each with "
        "its own median scoop; a scoop's reference is its group's, by the depth the camera measures (a nearly "
        "empty bowl's scoop dives less below the surface than a full one's). 1: one median scoop",
    )
    fallback_scoop: bool = Field(
        default=False,
        description="an anchored policy's checkpoint also holds the training demos' median scoop in the anchor's "
        "frame (the reference, what the Vis baseline replays), and at run time the policy follows it for the rest of "
        "a scoop that the network would end without a scoop: where, before the spoon has been below the estimated "
        "rim, the network turns back up (its target 5 mm over the lowest tip so far) or says done. It joins the "
        "reference where the reference passes the spoon's height. A scoop the network makes is never changed: the "
        "network's hover over a bowl and food it was not trained on (an orange soup in the small orange bowl) "
        "scoops nothing",
    )
    fallback_stall_steps: int | None = Field(
        default=None,
        ge=1,
        description="with fallback_scoop: also where the spoon has stood still (under 1 mm a policy step) below the "
        "rim, 5 mm or more short of its last target, for this many policy steps in a row: the reference from its "
        "pose nearest the spoon after its dive. A spoon held short of its target (by the safety layer or a bound, "
        "in a meal's later scoops) sees the same state and asks again, step after step. null: not on a stall",
    )
    z_dropout: float = Field(default=0.0, ge=0.0, lt=1.0, description="dropout on each frame's z while training")
    done_progress: float = Field(default=0.95, gt=0.0, le=1.0, description="done once predicted progress reaches it")
    max_steps_factor: float = Field(
        default=1.1, ge=1.0, description="done at the latest after this x the longest demo's steps"
    )

    @model_validator(mode="after")
    def _absolute_inputs_need_an_anchor(self) -> BCModelConfig:
        if not self.absolute_inputs and self.action != "anchored":
            raise ValueError(
                f"absolute_inputs: false needs action: anchored (a {self.action!r} policy has no other input "
                "that says where the spoon is)"
            )
        if not self.scoop_point_input and not self.absolute_inputs:
            raise ValueError("scoop_point_input: false needs absolute_inputs: true (without them no scoop point "
                             "is fed anyway)")
        for key, on in (("residual_bound_m", self.residual_bound_m is not None),
                        ("residual_bound_rad", self.residual_bound_rad is not None),
                        ("reference_timing", self.reference_timing),
                        ("reference_bins", self.reference_bins > 1),
                        ("reference_wait_m", self.reference_wait_m is not None)):
            if on and not self.reference_scoop:
                raise ValueError(f"{key} needs reference_scoop: true (it bounds or times the offset from the "
                                 "reference scoop)")
        if self.level_rim_over_floor_m is not None and self.anchor_z != "surface":
            raise ValueError("level_rim_over_floor_m needs anchor_z: surface (with floor the level input is already "
                             "the food's height over the floor)")
        if self.fallback_stall_steps is not None and not self.fallback_scoop:
            raise ValueError("fallback_stall_steps needs fallback_scoop: true (it says when to follow the fallback "
                             "scoop)")
        if self.action != "anchored":  # the options of the anchor's frame: (key, its value as written, needs one)
            for key, shown, on in (("anchor_heading", "true", self.anchor_heading),
                                   ("back_corner_clearance_m", str(self.back_corner_clearance_m),
                                    self.back_corner_clearance_m is not None),
                                   ("thin_food_submersion_m", str(self.thin_food_submersion_m),
                                    self.thin_food_submersion_m is not None),
                                   ("level_rim_over_floor_m", str(self.level_rim_over_floor_m),
                                    self.level_rim_over_floor_m is not None),
                                   ("room_scale", "true", self.room_scale),
                                   ("lowest_input", "true", self.lowest_input),
                                   ("reference_scoop", "true", self.reference_scoop),
                                   ("fallback_scoop", "true", self.fallback_scoop),
                                   ("anchor_z", self.anchor_z, self.anchor_z != "surface")):
                if on:
                    raise ValueError(f"{key}: {shown} needs action: anchored (a {self.action!r} policy has no anchor)")
        return self


class BCOptimConfig(_Strict):
    epochs: int = Field(default=100, ge=1, le=100_000)
    batch_size: int = Field(default=64, ge=2)
    lr: float = Field(default=1e-3, gt=0.0)
    z_lr_scale: float = Field(default=0.1, gt=0.0, description="the z heads, pretrained, learn slower")
    weight_decay: float = Field(default=1e-4, ge=0.0)
    fine_tune: Literal["z_heads", "none"] = Field(
        default="z_heads", description="z_heads: z's projection and fullness heads learn from the BC loss"
    )
    q_noise_rad: float = Field(
        default=0.02, ge=0.0, description="std of noise on the joint inputs; the target stays the demonstrated one"
    )
    tip_noise_m: float = Field(
        default=0.003, ge=0.0, description="anchored: std of noise on the tip-position inputs (angles get q_noise_rad)"
    )
    progress_weight: float = Field(default=1.0, ge=0.0)
    eval_every: int = Field(default=25, ge=1, description="epochs between validation passes")
    seed: int = 0
    threads: int = Field(default=1, ge=1)


class BCDataConfig(_Strict):
    demos: str = Field(default="data/demos.hdf5", description="imrl-record output")
    train_filter: str = "train"
    valid_filter: str | None = "valid"
    success_only: bool = Field(default=True, description="train on the successful demos only (robomimic's 'success')")
    augment_copies: int = Field(
        default=0, ge=0, le=16,
        description="augmented copies of every training frame the image trunk encodes (each its own draw of "
        "`augment`); each training sample takes the clean frame or one of them at random, frame by frame. "
        "0: the clean frames only",
    )
    augment: AugmentConfig = AugmentConfig(crop_scale=(0.9, 1.0), hflip=0.0, brightness=0.3, contrast=0.3,
                                           saturation=0.3, hue=0.05, blur_p=0.2, channel_gain=0.2,
                                           shift_px=4)

    @model_validator(mode="after")
    def _no_flip(self) -> BCDataConfig:
        if self.augment.hflip > 0.0:
            raise ValueError(
                f"bc.data.augment.hflip must be 0 (got {self.augment.hflip}): a mirrored frame would be labelled "
                "with the unmirrored action"
            )
        return self


class BCTrainConfig(_Strict):
    """``imrl-train --stage bc``: behaviour cloning on a trained representation."""

    representation_checkpoint: str | None = Field(
        default=None, description="a representation checkpoint; null: the one this run's representation stage wrote"
    )
    model: BCModelConfig = BCModelConfig()
    optim: BCOptimConfig = BCOptimConfig()
    data: BCDataConfig = BCDataConfig()
    storage: Literal["fp16", "fp32"] = Field(default="fp16", description="the deployable checkpoint's tensors")


class PolicyTrainConfig(_Strict):
    """``imrl-train CONFIG``: the representation stage, then BC on it (configs/policy/imrl.yaml)."""

    representation: RepresentationTrainConfig = RepresentationTrainConfig()
    bc: BCTrainConfig = BCTrainConfig()
