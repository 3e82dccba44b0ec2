"""A PNG of hung garments to look at: ``python -m model_export.figures.garment_preview``."""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from model_export.garments.hanging import GARMENT_CLASSES, GRASP_MODES, hang_garment, make_item  # noqa: E402


def render_preview(path: str, item_seed: int = 0, config_seed: int = 0) -> None:
    """One row per class, one column per grasp mode, two views each; shaded trisurf."""
    fig = plt.figure(figsize=(2.6 * 2 * len(GRASP_MODES), 3.6 * len(GARMENT_CLASSES)))
    for r, class_name in enumerate(GARMENT_CLASSES):
        item = make_item(class_name, item_seed)
        for c, mode in enumerate(GRASP_MODES):
            hung = hang_garment(item, mode, config_seed)
            v = hung.vertices_gripper_m
            for view in range(2):
                slot = 1 + 2 * (c + r * len(GRASP_MODES)) + view
                ax = fig.add_subplot(
                    len(GARMENT_CLASSES), 2 * len(GRASP_MODES), slot, projection="3d"
                )
                ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=hung.faces, color="#9db8d9",
                                linewidth=0.0, antialiased=False, shade=True)  # fmt: skip
                ax.scatter([0], [0], [0], color="red", s=12)
                half = 0.5 * float((v.max(axis=0) - v.min(axis=0)).max()) + 0.02
                mid = 0.5 * (v.max(axis=0) + v.min(axis=0))
                ax.set_xlim(mid[0] - half, mid[0] + half)
                ax.set_ylim(mid[1] - half, mid[1] + half)
                ax.set_zlim(mid[2] - half, mid[2] + half)
                ax.set_box_aspect((1, 1, 1), zoom=1.5)
                ax.set_proj_type("ortho")
                ax.view_init(elev=8, azim=-90 + 90 * view)
                ax.set_axis_off()
                if view == 0:
                    ax.set_title(f"{class_name} {mode}\n{hung.n_frames}f settled={hung.settled}",
                                 fontsize=7)  # fmt: skip
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.97, wspace=0, hspace=0.05)
    fig.savefig(path, dpi=90)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="/tmp/garments_preview.png")
    parser.add_argument("--item-seed", type=int, default=0)
    parser.add_argument("--config-seed", type=int, default=0)
    args = parser.parse_args()
    render_preview(args.out, item_seed=args.item_seed, config_seed=args.config_seed)
    print(args.out)


if __name__ == "__main__":
    main()
