"""A gallery of the sketched garment family: each class's outline as meshed, and the garment
hung by the product's solver (`garments.sketched`, the wide set's fourth draw).

    python -m model_export.figures.sketch_gallery --out reports/figures/sketch_gallery.png

Two items a class (seeds 11 and 12): the rest mesh seen from the front (x-z), then the settled
garment seen from the side (x-z, gripper at the top), from a random grasp and from the lowest
point. Synthetic only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from model_export.datasets.captures import hang_config  # noqa: E402
from model_export.datasets.garment_set import GarmentConfig  # noqa: E402
from model_export.garments.sketched import SKETCH_CLASSES, sketched_garment  # noqa: E402

SEEDS = (11, 12)
GRASPS = ("random", "lowest")


def render_gallery(out: Path) -> Path:
    fig, axes = plt.subplots(2 * len(SEEDS), len(SKETCH_CLASSES), figsize=(15, 12))
    for c, cls in enumerate(SKETCH_CLASSES):
        for r, (seed, grasp) in enumerate(zip(SEEDS, GRASPS, strict=True)):
            v, f = sketched_garment(cls, seed)
            rest, hung = axes[2 * r, c], axes[2 * r + 1, c]
            rest.triplot(v[:, 0], v[:, 2], f, lw=0.2)
            rest.set_title(f"{cls}, item {seed}: the sketch as meshed", fontsize=8)
            h, _ = hang_config(GarmentConfig(cls, seed, grasp, 0), family="sketched")
            hung.scatter(h[:, 0], h[:, 2], s=0.3, c=h[:, 1], cmap="coolwarm")
            hung.set_title(f"hung, {grasp} grasp", fontsize=8)
            for ax in (rest, hung):
                ax.set_aspect("equal")
                ax.tick_params(labelsize=6)
    title = "Sketched garment family (synthetic): outlines inflated, hung by XPBD"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("reports/figures/sketch_gallery.png"))
    a = ap.parse_args()
    print(f"wrote {render_gallery(a.out)}")


if __name__ == "__main__":
    main()
