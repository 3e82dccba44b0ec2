"""The k-NN convolution network of the paper (Fig. 3), in PyTorch."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812  (the PyTorch convention)
from torch import nn

from service.pipeline.flow import Preprocessing


@dataclass(frozen=True)
class NetworkConfig:
    """Layer sizes from the paper: 731,927 trainable parameters with 55 classes."""

    k: int = Preprocessing.k
    conv_channels: tuple[int, ...] = (32, 128, 512)
    fc_channels: tuple[int, ...] = (256, 128)
    n_classes: int = 55


def flat_neighbour_index(knn: torch.Tensor) -> torch.Tensor:
    """(B, n, k) per-cloud indices -> (B*n*k,) indices into the batch's B*n points."""
    b, n, _ = knn.shape
    offsets = (torch.arange(b, device=knn.device) * n).view(b, 1, 1)
    return (knn + offsets).reshape(-1)


def gather_neighbours(x: torch.Tensor, flat_index: torch.Tensor, k: int) -> torch.Tensor:
    """Concatenate the features of each point's k neighbours in distance order.

    Parameters
    ----------
    x : (B, n, d) float32 per-point features.
    flat_index : (B*n*k,) int64 from `flat_neighbour_index`.

    Returns
    -------
    (B*n, k*d) float32.
    """
    b, n, d = x.shape
    # embedding's backward is a sorted segment sum, much faster on CPU than index_put_.
    return F.embedding(flat_index, x.reshape(b * n, d)).reshape(b * n, k * d)


class KnnConv(nn.Module):
    """KnnConv(k, d, m): a 1x1 Conv1d over the (k*d)-channel neighbourhood tensor.

    The 1x1 convolution is applied as the equivalent matrix product on (B*n, k*d) rows.
    """

    def __init__(self, k: int, d: int, m: int) -> None:
        super().__init__()
        self.k = k
        self.conv = nn.Conv1d(k * d, m, kernel_size=1)

    def forward(self, x: torch.Tensor, flat_index: torch.Tensor) -> torch.Tensor:
        """(B, n, d), (B*n*k,) -> (B*n, m)."""
        rows = gather_neighbours(x, flat_index, self.k)
        return F.linear(rows, self.conv.weight.squeeze(-1), self.conv.bias)


class Encoder(nn.Module):
    """Three KnnConv+BN layers (ReLU after the first two), max-pooled to a 512-D feature."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        dims = (3, *config.conv_channels)
        self.convs = nn.ModuleList(
            KnnConv(config.k, d, m) for d, m in zip(dims[:-1], dims[1:], strict=True)
        )
        self.norms = nn.ModuleList(nn.BatchNorm1d(m) for m in config.conv_channels)

    def forward(self, points: torch.Tensor, knn: torch.Tensor) -> torch.Tensor:
        """(B, n, 3) float32, (B, n, k) int64 -> (B, 512) float32."""
        b, n, _ = points.shape
        flat = flat_neighbour_index(knn)
        x = points
        last = len(self.convs) - 1
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms, strict=True)):
            h = norm(conv(x, flat))
            if i < last:
                h = torch.relu(h)
            x = h.reshape(b, n, -1)
        return x.amax(dim=1)


class Classifier(nn.Module):
    """The pretraining head: FC(256)+BN+ReLU, FC(128)+BN+ReLU, FC(c), log-softmax."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = config.conv_channels[-1]
        for c in config.fc_channels:
            layers += [nn.Linear(width, c), nn.BatchNorm1d(c), nn.ReLU()]
            width = c
        layers += [nn.Linear(width, config.n_classes), nn.LogSoftmax(dim=1)]
        self.layers = nn.Sequential(*layers)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        return self.layers(feature)


class KnnNet(nn.Module):
    """Encoder plus pretraining head; `encoder` alone is what the service runs."""

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__()
        self.config = config or NetworkConfig()
        self.encoder = Encoder(self.config)
        self.head = Classifier(self.config)

    def forward(self, points: torch.Tensor, knn: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(points, knn))


def count_trainable_parameters(module: nn.Module) -> int:
    """Number of trainable scalars."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
