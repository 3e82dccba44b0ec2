"""Write the committed sample capture: one synthetic T-shirt, 36 views, as a robot posts it.

python -m model_export.datasets.sample --out samples/capture
"""

from __future__ import annotations

import argparse
from pathlib import Path

from model_export.datasets.garment_set import GarmentConfig, capture_of
from model_export.sensor.upload import write_wire

SAMPLE = GarmentConfig("tshirt", item_seed=990_001, grasp_mode="random", config_seed=3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("samples/capture"))
    args = ap.parse_args()
    write_wire(capture_of(SAMPLE), args.out, fmt="npz", depth_unit="mm")
    (args.out / "README.md").write_text(
        "# Sample capture\n\nA synthetic T-shirt (item seed 990001, never in any training set), "
        "grasped at a random point, hung by the project's XPBD cloth solver and rendered by its "
        "virtual Kinect-class depth sensor (gripper, wall, floor and sensor noise in view): "
        "36 frames of 640x480 uint16 millimetres (`depth.npz`, key `depth`) and the intrinsics "
        "and poses (`meta.json`) exactly as `POST /v1/classify` takes them.\n\n"
        "Regenerate with `python -m model_export.datasets.sample --out samples/capture`.\n"
    )


if __name__ == "__main__":
    main()
