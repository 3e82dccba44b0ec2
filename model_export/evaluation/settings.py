"""The settings of one evaluation run: the full paper-scale run and the reduced CI mode."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from model_export.evaluation.clouds import DEFAULT_CACHE, CaptureSettings
from model_export.evaluation.depth_cnn import DepthCnnSettings


@dataclass(frozen=True)
class EvaluationSettings:
    """Everything one evaluation run depends on; the CLI only builds this."""

    replicas_root: Path = Path("data/replicas")
    cache_root: Path = DEFAULT_CACHE
    reports_dir: Path = Path("reports")
    bundle_dir: Path = Path("bundles/paper")
    # Where the evaluated bundle (same encoder, SVM fitted on every replica capture) is written;
    # None writes none. The full run rewrites the paper bundle in place (the reproduction).
    bundle_out: Path | None = Path("bundles/paper")
    # Fused garment sets of other seeds (towels held at a corner too, which the replicas lack)
    # that the written bundle's SVM is also fitted on, and cross-checked on.
    extra_sets: tuple[Path, ...] = (
        Path("data/garment_sets/garments_first.npz"),
        Path("data/garment_sets/garments_second.npz"),
    )
    # The bundle whose recipe (descriptors, logistic regression and its C, from bundle.json) is
    # also run through the protocol, beside the paper's SVM; None leaves it out.
    recipe_bundle: Path | None = Path("bundles/default")
    items_per_class: int | None = None
    configs_per_item: int | None = None
    capture: CaptureSettings = field(default_factory=CaptureSettings)
    depth_cnn: DepthCnnSettings = field(default_factory=DepthCnnSettings)
    transfer_dataset: str = "lowest_point"
    transfer_configs_per_item: int | None = 5
    transfer_source: CaptureSettings = CaptureSettings(distance_m=1.2)
    # At 1.2 m most garments do not fit a level 640x480 view and `sample_rig` pushes the camera
    # back (to 1.8 m on average), so the far sensor stands at 2.4 m to keep the two apart.
    transfer_target: CaptureSettings = CaptureSettings(width_px=320, height_px=240,
                                                       distance_m=2.4)  # fmt: skip
    hang_missing: bool = False
    workers: int = 2
    seed: int = 0


def reduced_settings() -> EvaluationSettings:
    """The CI mode: a few items and views at low resolution, a short CNN schedule, and one
    process (spawning a worker costs more than the few configurations it would take). It
    writes no bundle unless asked to: an SVM on 15 captures must not replace the default."""
    capture = CaptureSettings(views_stride=4, width_px=160, height_px=120)
    return EvaluationSettings(
        items_per_class=3,
        configs_per_item=1,
        capture=capture,
        depth_cnn=DepthCnnSettings(epochs=3, train_views_stride=1),
        transfer_configs_per_item=1,
        transfer_source=replace(capture, distance_m=1.2),
        transfer_target=replace(capture, width_px=120, height_px=90, distance_m=2.4),
        workers=1,
        bundle_out=None,
        extra_sets=(),
    )
