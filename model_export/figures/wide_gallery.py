"""A gallery of the wide training set, drawn from its stored shards (no rendering).

    python -m model_export.figures.wide_gallery --root data/wide_set \
        --out reports/figures/wide_set_gallery.png

One row per class, the first stored configurations of each family/solver/rig and draw (the
second draw's rest shapes have dropped arms, wider stances, collars), and in the last two
columns the first of the third draw's partial turns (its turn in the title) and the first of the
fourth draw's sketched garments (`garments.sketched`); fused clouds seen from the side (x-z,
gripper at the top).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from model_export.datasets.wide_set import config_of, draw_of, load_wide_set  # noqa: E402
from model_export.garments.hanging import GARMENT_CLASSES  # noqa: E402

COLUMNS = 10


def render_gallery(root: Path, out: Path) -> Path:
    clouds, tags = load_wide_set(root)
    fig, axes = plt.subplots(len(GARMENT_CLASSES), COLUMNS, figsize=(1.9 * COLUMNS, 2.6 * 5))
    for r, cls in enumerate(GARMENT_CLASSES):
        first: dict[tuple[str, str, str, int], int] = {}
        partial = sketched = None
        for j in np.flatnonzero(tags["label"] == cls):
            draw = draw_of(int(tags["index"][j]))
            if draw == 4:
                sketched = int(j) if sketched is None else sketched
                continue
            if draw == 3:
                if partial is None and config_of(int(tags["index"][j]))["turn_deg"] is not None:
                    partial = int(j)
                continue
            kind = (str(tags["rig"][j]), str(tags["family"][j]), str(tags["solver"][j]), draw)
            first.setdefault(kind, int(j))
        # Every family, solver and draw on the product's rig first, then on the second rig.
        ordered = [first[k] for k in sorted(first, key=lambda k: (k[0] != "product", k))]
        tail = [k for k in (partial, sketched) if k is not None]
        picks = ordered[: COLUMNS - len(tail)] + tail
        for c, ax in enumerate(axes[r]):
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(picks):
                continue
            k = picks[c]
            p = clouds[k]
            ax.scatter(p[:, 0], p[:, 2], s=0.3, c=p[:, 1], cmap="coolwarm")
            ax.set_aspect("equal")
            turn = config_of(int(tags["index"][k]))["turn_deg"]
            ax.set_title(f"{cls}: {tags['family'][k]}, {tags['solver'][k]}, "
                         f"draw {draw_of(int(tags['index'][k]))}\n"
                         f"{tags['camera'][k]}, {tags['grasp'][k]} grasp"
                         + (f", {turn:.0f}° turn" if turn is not None else ""),
                         fontsize=6)  # fmt: skip
    fig.suptitle(f"Wide training set (synthetic): {len(clouds)} fused clouds stored", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--root", type=Path, default=Path("data/wide_set"))
    ap.add_argument("--out", type=Path, default=Path("reports/figures/wide_set_gallery.png"))
    a = ap.parse_args()
    print(f"wrote {render_gallery(a.root, a.out)}")


if __name__ == "__main__":
    main()
