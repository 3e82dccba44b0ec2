"""A wrist turn that arrives a few frames at a time: the session route's capture so far.

Each frame is segmented once, when it arrives (`flow.segment_capture`: frames are independent
until integration). An answer fuses every crop received so far with `flow.fuse_segmented`,
the function that the one-shot route calls, so that a session which has received every frame
holds exactly the cloud of one request with all of them (a test checks it bit for bit). The
support planes are searched over all the crops so far, as one request does; the TSDF is
integrated afresh from the kept crops at each answer, because an open3d voxel grid
preallocates about 32 MB, too much to hold per open session (measured in `reports/sessions.md`:
the last answer of a 36-view session costs about half a one-shot request).

`turn_coverage_deg` measures how much of the circle the views cover, and `StoppingRule` says
when the answer is settled: the views cover at least `min_turn_deg` and the top probability
is at least `min_top_probability` (fitted on the product's own captures,
`model_export.evaluation.capture_faults`, and stored in bundle.json).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from service.errors import InvalidCapture
from service.pipeline.capture import MAX_FRAMES, Capture, Intrinsics
from service.pipeline.flow import Preprocessing, Timings, fuse_segmented, segment_capture
from service.pipeline.refine import RefineReport, RefineSettings
from service.pipeline.segment import Crop, Region


def turn_coverage_deg(T_world_gripper: np.ndarray) -> float:
    """Degrees of the circle about the world's z axis that the frames' wrist angles cover:
    360 minus the widest gap between neighbouring angles (0 for one frame)."""
    if len(T_world_gripper) < 2:
        return 0.0
    R0 = T_world_gripper[0, :3, :3]
    rel = np.einsum("ji,njk->nik", R0, T_world_gripper[:, :3, :3])
    angles = np.sort(np.mod(np.degrees(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])), 360.0))
    gaps = np.diff(np.concatenate([angles, [angles[0] + 360.0]]))
    return float(min(360.0, max(0.0, 360.0 - gaps.max())))


@dataclass(frozen=True)
class StoppingRule:
    """Settled: the views cover min_turn_deg of the circle and the top probability is at least
    min_top_probability. The defaults never settle before the full turn."""

    min_turn_deg: float = 350.0
    min_top_probability: float = 0.0
    chosen_on: str = "default: the whole turn"

    def settled(self, turn_deg: float, top_probability: float) -> bool:
        return turn_deg >= self.min_turn_deg and top_probability >= self.min_top_probability

    @classmethod
    def from_manifest(cls, manifest: dict[str, Any]) -> StoppingRule:
        raw = manifest.get("stopping_rule")
        if not isinstance(raw, dict):
            return cls()
        return cls(
            min_turn_deg=float(raw["min_turn_deg"]),
            min_top_probability=float(raw["min_top_probability"]),
            chosen_on=str(raw.get("chosen_on", "")),
        )


def _compact(crop: Crop | None) -> Crop | None:
    """The crop with its pixel indices in 32 bits: the same pixels, a fifth less memory held
    per frame."""
    if crop is None:
        return None
    return replace(crop, rows=crop.rows.astype(np.int32), cols=crop.cols.astype(np.int32))


def _crop_bytes(crop: Crop | None) -> int:
    """What the crop takes once held (`_compact`: 4-byte pixel indices)."""
    if crop is None:
        return 0
    return crop.values_m.nbytes + 4 * (len(crop.rows) + len(crop.cols)) + crop.points_m.nbytes


def added_bytes(crops: list[Crop | None], n_frames: int) -> int:
    """What keeping these crops and their frames' two poses costs, bytes."""
    return sum(_crop_bytes(c) for c in crops) + n_frames * 2 * 16 * 8


@dataclass
class PartialCapture:
    """The frames of one wrist turn received so far, each already segmented."""

    intrinsics: Intrinsics
    preprocessing: Preprocessing
    region: Region
    floor_z_m: float | None = None
    crops: list[Crop | None] = field(default_factory=list)
    T_world_camera: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    T_world_gripper: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    nbytes: int = 0

    @property
    def n_views(self) -> int:
        return len(self.crops)

    def segment(self, frames: Capture, timings: Timings | None = None) -> list[Crop | None]:
        """The crops of new frames (validated as a capture of their own); nothing is kept yet,
        so that a refused batch leaves the session as it was."""
        if frames.intrinsics != self.intrinsics:
            raise InvalidCapture("the frames' intrinsics differ from the session's.")
        if self.n_views + frames.n_frames > MAX_FRAMES:
            raise InvalidCapture(
                f"the session holds {self.n_views} frames; {frames.n_frames} more would pass "
                f"the limit of {MAX_FRAMES}."
            )
        return segment_capture(frames, self.region, timings)

    def extend(self, frames: Capture, crops: list[Crop | None]) -> None:
        """Keep new frames' crops and poses (after `segment`)."""
        self.crops = self.crops + [_compact(c) for c in crops]
        self.T_world_camera = np.concatenate([self.T_world_camera, frames.T_world_camera])
        self.T_world_gripper = np.concatenate([self.T_world_gripper, frames.T_world_gripper])
        self.nbytes += added_bytes(crops, frames.n_frames)

    def fuse(
        self,
        timings: Timings | None = None,
        refine: RefineSettings | None = None,
        refine_report: RefineReport | None = None,
    ) -> np.ndarray:
        """The cloud of every frame so far, exactly as `flow.fuse_capture` fuses them."""
        return fuse_segmented(self.crops, self.T_world_camera, self.T_world_gripper,
                              self.preprocessing, timings, self.floor_z_m, refine,
                              refine_report)  # fmt: skip

    @property
    def turn_deg(self) -> float:
        """`turn_coverage_deg` of the frames so far, to a thousandth of a degree (the figure
        the answer reports and the stopping rule reads)."""
        return round(turn_coverage_deg(self.T_world_gripper), 3)
