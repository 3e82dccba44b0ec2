"""A visual check of the replicas.

    python -m model_export.figures.replica_gallery --out reports/figures/...png

Fifteen replica configurations (every class; random, lowest-point and unfolding grasps) are hung,
rendered by the virtual sensor and fused by the service's own pipeline. Each is shown as its
first depth frame (gripper, wall, floor and table in view) and as the fused cloud seen from the
front and from the side (gravity-aligned gripper frame, the gripper at the red cross).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from model_export.datasets.replicas import replica_configs  # noqa: E402
from model_export.datasets.store import ReplicaConfig, hang_config, stored_vertices  # noqa: E402
from model_export.sensor.render import frame_and_render  # noqa: E402
from service.pipeline.flow import Preprocessing, fuse_capture  # noqa: E402

# (dataset, item_id, item_config): three per class, one figure row per class.
GALLERY = (
    ("random_grasp", "rg-pants-0", 0), ("lowest_point", "lp-pants-0", 0),
    ("unfolding_point", "lp-pants-1", 0),
    ("random_grasp", "rg-shorts-1", 3), ("lowest_point", "lp-shorts-0", 0),
    ("lowest_point", "lp-shorts-2", 20),
    ("random_grasp", "rg-shirt-0", 5), ("lowest_point", "lp-shirt-1", 2),
    ("unfolding_point", "lp-shirt-2", 1),
    ("random_grasp", "rg-tshirt-3", 7), ("lowest_point", "lp-tshirt-0", 25),
    ("unfolding_point", "lp-tshirt-4", 3),
    ("random_grasp", "rg-towel-0", 0), ("random_grasp", "rg-towel-1", 9),
    ("random_grasp", "rg-towel-2", 17),
)  # fmt: skip


def gallery_configs() -> list[ReplicaConfig]:
    """The GALLERY configurations, looked up in the replica definitions."""
    by_key = {}
    for dataset in {d for d, _, _ in GALLERY}:
        by_key.update({(dataset, c.item_id, c.item_config): c for c in replica_configs(dataset)})
    return [by_key[key] for key in GALLERY]


def _cloud_panel(ax, points_m: np.ndarray, axis: int, rng: np.random.Generator) -> None:
    keep = rng.choice(len(points_m), size=min(len(points_m), 5000), replace=False)
    p = points_m[keep]
    ax.scatter(p[:, axis], p[:, 2], s=0.3, c=p[:, 1 - axis], cmap="viridis", linewidths=0)
    ax.plot([0], [0], "r+", ms=8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.tick_params(labelsize=5)


def render_gallery(out: Path, n_views: int, seed: int = 0) -> None:
    """Hang, render (n_views frames, VGA) and fuse every GALLERY configuration into one PNG."""
    configs = gallery_configs()
    rng = np.random.default_rng(seed)
    preprocessing = Preprocessing()
    fig, axes = plt.subplots(5, 9, figsize=(21, 17), gridspec_kw={"width_ratios": [2, 1, 1] * 3})
    for k, config in enumerate(configs):
        t = time.perf_counter()
        hung = hang_config(config)
        vertices = stored_vertices(hung).astype(np.float32)
        capture = frame_and_render(
            vertices, hung.faces, n_views, config.width, config.height,
            np.random.default_rng(config.rig_seed),
        )  # fmt: skip
        points = fuse_capture(capture, preprocessing)
        row, col = divmod(k, 3)
        depth = np.ma.masked_equal(capture.depth_m[0], 0.0)
        ax = axes[row, 3 * col]
        near_m, far_m = np.percentile(depth.compressed(), [0.5, 99.5])
        ax.imshow(depth, cmap="turbo", vmin=near_m, vmax=far_m)
        ax.set_axis_off()
        ax.set_title(
            f"{config.class_name} {config.grasp_mode} {config.item_id}#{config.item_config}\n"
            f"{hung.n_frames} frames, settled={hung.settled}, "
            f"{-vertices[:, 2].min():.2f} m long",
            fontsize=7,
        )
        for j, axis in enumerate((0, 1)):
            _cloud_panel(axes[row, 3 * col + 1 + j], points, axis, rng)
            axes[row, 3 * col + 1 + j].set_title(
                f"fused {'front x-z' if axis == 0 else 'side y-z'}\n{len(points)} points",
                fontsize=6,
            )
        print(
            f"{config.dataset:16s} {config.item_id:12s} #{config.item_config:<3d} "
            f"settled={hung.settled} frames={hung.n_frames} fused={len(points)} "
            f"{time.perf_counter() - t:.1f} s",
            flush=True,
        )
    fig.suptitle(
        f"Replica garments: depth frame 0 of {n_views} (VGA, colour = depth, near blue; "
        "missing pixels white) and the fused cloud (metres; gripper at the red cross)",
        fontsize=10,
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("reports/figures/garment_gallery.png"))
    ap.add_argument("--views", type=int, default=24, help="frames per capture (replicas: 40-90)")
    args = ap.parse_args()
    render_gallery(args.out, args.views)
    print(args.out)


if __name__ == "__main__":
    main()
