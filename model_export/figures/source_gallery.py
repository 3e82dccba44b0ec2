"""A gallery of the cross-design benchmark's sources, beside the product's own garments.

    python -m model_export.figures.source_gallery --out reports/figures/generalization_gallery.png

One row per source: a full depth frame of one capture (what the camera saw, room included), then
the fused cloud of one capture of every class, seen from the side (x-z, gripper at the top).
The captures are the benchmark's own (`model_export.evaluation.sources`), made again here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from model_export.evaluation.sources import SOURCES, Sizes, cases, make_capture  # noqa: E402
from model_export.garments.hanging import GARMENT_CLASSES  # noqa: E402
from service.pipeline.flow import Preprocessing, fuse_capture  # noqa: E402


def _picks(foreign_root: Path | None) -> dict[str, list]:
    """Per source, the first case of every class it holds."""
    chosen: dict[str, dict[str, object]] = {s: {} for s in SOURCES}
    for case in cases(Sizes(foreign_seeds=1), foreign_root):
        chosen[case.source].setdefault(case.label, case)
    return {s: [v[c] for c in GARMENT_CLASSES if c in v] for s, v in chosen.items()}


def render_gallery(out: Path, foreign_root: Path | None = None) -> Path:
    prep = Preprocessing()
    picks = _picks(foreign_root)
    cols = 1 + len(GARMENT_CLASSES)
    fig, axes = plt.subplots(len(SOURCES), cols, figsize=(2.2 * cols, 2.6 * len(SOURCES)))
    for r, source in enumerate(SOURCES):
        for ax in axes[r]:
            ax.set_xticks([])
            ax.set_yticks([])
        for k, case in enumerate(picks[source]):
            capture, camera = make_capture(case, foreign_root)
            if k == 0:
                depth = capture.depth_m[0].astype(float)
                axes[r, 0].imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
                axes[r, 0].set_title(f"{source}\n{camera}, {capture.n_frames} views", fontsize=7)
            points = fuse_capture(capture, prep)
            ax = axes[r, 1 + GARMENT_CLASSES.index(case.label)]
            ax.scatter(points[:, 0], points[:, 2], s=0.2, c=points[:, 1], cmap="coolwarm")
            ax.set_aspect("equal")
            name = case.garment.name if hasattr(case.garment, "name") else case.item
            ax.set_title(f"{case.label}: {name}\n{case.garment.grasp_mode} grasp", fontsize=6)
    fig.suptitle("Synthetic captures of every benchmark source (foreign rows: third-party "
                 "designs, test only)", fontsize=9)  # fmt: skip
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("reports/figures/generalization_gallery.png"))
    ap.add_argument("--foreign", type=Path, help="folder of the foreign meshes (default shared/)")
    a = ap.parse_args()
    print(f"wrote {render_gallery(a.out, a.foreign)}")


if __name__ == "__main__":
    main()
