"""The k-NN convolution network of the paper (Fig. 3), in PyTorch."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class NetworkConfig:
    """Layer sizes from the paper: 731,927 trainable parameters with 55 classes."""

    k: int = 8
    conv_channels: tuple[int, ...] = (32, 128, 512)
    fc_channels: tuple[int, ...] = (256, 128)
    n_classes: int = 55


def gather_neighbours(x: torch.Tensor, knn: torch.Tensor) -> torch.Tensor:
    """Concatenate the features of each point's k neighbours in distance order.

    Parameters
    ----------
    x : (B, n, d) float32 per-point features.
    knn : (B, n, k) int64 neighbour indices into the n points of the same cloud.

    Returns
    -------
    (B, n, k*d) float32.
    """
    b, n, d = x.shape
    k = knn.shape[2]
    offsets = (torch.arange(b, device=x.device) * n).view(b, 1, 1)
    flat = (knn + offsets).reshape(-1)
    return x.reshape(b * n, d)[flat].reshape(b, n, k * d)


class KnnConv(nn.Module):
    """KnnConv(k, d, m): a 1x1 Conv1d over the (k*d)-channel neighbourhood tensor."""

    def __init__(self, k: int, d: int, m: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(k * d, m, kernel_size=1)

    def forward(self, x: torch.Tensor, knn: torch.Tensor) -> torch.Tensor:
        """(B, n, d), (B, n, k) -> (B, m, n)."""
        return self.conv(gather_neighbours(x, knn).transpose(1, 2))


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
        x = points
        last = len(self.convs) - 1
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms, strict=True)):
            h = norm(conv(x, knn))
            if i < last:
                h = torch.relu(h)
            x = h.transpose(1, 2)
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
