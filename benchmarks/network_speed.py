"""Training throughput and inference latency of the k-NN network on this CPU.

    python benchmarks/network_speed.py

Prints training clouds/s (forward + backward + Adam, batch 32, 1024 points) and inference
ms per cloud for ONNX Runtime and PyTorch eager on 2 threads, beside the compute floor of
1.14 GFLOP per 1024-point cloud; writes reports/network_speed.json.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from model_export.training.network import KnnNet, NetworkConfig
from model_export.training.onnx_export import export_encoder
from service.pipeline.encoder import OnnxEncoder
from service.pipeline.neighbours import knn_batch

REPO = Path(__file__).resolve().parent.parent
THREADS = 2


def gflop_per_cloud(n: int = 1024, k: int = 8, channels=(3, 32, 128, 512)) -> float:
    """Multiply-adds x 2 of the three k-NN convolutions (the FC head is negligible)."""
    return sum(2 * n * k * d * m for d, m in zip(channels[:-1], channels[1:], strict=True)) / 1e9


def main() -> None:
    torch.set_num_threads(THREADS)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, size=(32, 1024, 3)).astype(np.float32)
    knn = knn_batch(pts, 8)
    tp, tk = torch.from_numpy(pts), torch.from_numpy(knn)
    net = KnnNet(NetworkConfig())
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    labels = torch.from_numpy(rng.integers(0, 55, 32))
    net.train()
    times = []
    for i in range(6):
        t = time.perf_counter()
        opt.zero_grad()
        torch.nn.functional.nll_loss(net(tp, tk), labels).backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t)
    train_cps = 32 / float(np.median(times))

    net.eval()
    one_p, one_k = tp[:1], tk[:1]
    with torch.no_grad():
        net.encoder(one_p, one_k)
        t = time.perf_counter()
        for _ in range(20):
            net.encoder(one_p, one_k)
        torch_ms = (time.perf_counter() - t) / 20 * 1000
    with tempfile.TemporaryDirectory() as tmp:
        enc = OnnxEncoder(export_encoder(net.encoder, Path(tmp) / "e.onnx"), threads=THREADS)
        enc.features(pts[:1], knn[:1])
        t = time.perf_counter()
        for _ in range(20):
            enc.features(pts[:1], knn[:1])
        onnx_ms = (time.perf_counter() - t) / 20 * 1000
    floor = gflop_per_cloud()
    result = {
        "threads": THREADS,
        "gflop_per_cloud_forward": round(floor, 3),
        "train_clouds_per_s": round(train_cps, 1),
        "train_gflops_achieved": round(train_cps * 3 * floor, 1),
        "inference_ms_per_cloud": {
            "onnxruntime": round(onnx_ms, 2),
            "torch_eager": round(torch_ms, 2),
        },
        "inference_gflops_achieved": {
            "onnxruntime": round(floor / (onnx_ms / 1000), 1),
            "torch_eager": round(floor / (torch_ms / 1000), 1),
        },
    }
    print(json.dumps(result, indent=1))
    (REPO / "reports").mkdir(exist_ok=True)
    (REPO / "reports" / "network_speed.json").write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
