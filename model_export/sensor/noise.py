"""Depth errors of a structured-light camera (ASUS Xtion / Kinect v1): noise, steps and holes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

VGA_FOCAL_PX = 570.3


@dataclass(frozen=True)
class SensorNoise:
    """Depth errors of a structured-light camera; `SensorNoise.none()` is the noise-free oracle.

    The axial noise is sigma_z(z) = base + quad * (z - ref)^2 metres (Nguyen et al. 2012). Depth is
    quantised in disparity d = f b / z to 1 / disparity_subpixel pixels, which makes steps of about
    z^2 / (f b subpixel). Pixels go missing at grazing incidence, at depth jumps (a band of
    edge_band_px on each side, each dropped with edge_dropout_prob), where the projector, offset by
    baseline_m along camera x, casts a shadow, at random (speckle_fraction), and outside the range.
    """

    axial_sigma_base_m: float = 0.0012
    axial_sigma_quad_per_m: float = 0.0019
    axial_sigma_ref_m: float = 0.4
    disparity_focal_px: float = VGA_FOCAL_PX
    baseline_m: float = 0.075
    disparity_subpixel: int = 8
    max_incidence_deg: float = 78.0
    edge_jump_rel: float = 0.03
    edge_band_px: int = 1
    edge_dropout_prob: float = 0.8
    speckle_fraction: float = 0.01
    projector_shadow: bool = True
    min_range_m: float = 0.5
    max_range_m: float = 4.5

    @classmethod
    def none(cls) -> SensorNoise:
        """Ideal pinhole depth: no noise, no quantisation, no holes, no range limits."""
        return cls(
            axial_sigma_base_m=0.0,
            axial_sigma_quad_per_m=0.0,
            disparity_subpixel=0,
            max_incidence_deg=90.0,
            edge_band_px=0,
            speckle_fraction=0.0,
            projector_shadow=False,
            min_range_m=0.0,
            max_range_m=float("inf"),
        )

    def axial_sigma_m(self, z_m: np.ndarray) -> np.ndarray:
        """Standard deviation of the depth error at optical depth z_m, metres."""
        dz_m = np.asarray(z_m) - self.axial_sigma_ref_m
        return self.axial_sigma_base_m + self.axial_sigma_quad_per_m * dz_m**2

    def quantisation_step_m(self, z_m: np.ndarray) -> np.ndarray:
        """Depth step between adjacent disparity levels at depth z_m, metres (0: unquantised)."""
        if self.disparity_subpixel <= 0:
            return np.zeros_like(np.asarray(z_m, dtype=np.float64))
        fb_px_m = self.disparity_focal_px * self.baseline_m
        return np.asarray(z_m) ** 2 / (fb_px_m * self.disparity_subpixel)


def _edge_pixels(z_m: np.ndarray, noise: SensorNoise) -> np.ndarray:
    edge = np.zeros(z_m.shape, dtype=bool)
    rel = np.float32(noise.edge_jump_rel)
    with np.errstate(invalid="ignore"):
        for a, b in ((z_m[:, :-1], z_m[:, 1:]), (z_m[:-1, :], z_m[1:, :])):
            jump = np.abs(a - b) > rel * np.minimum(a, b)
            edge[: a.shape[0], : a.shape[1]] |= jump
            edge[-a.shape[0] :, -a.shape[1] :] |= jump
    if noise.edge_band_px > 1:
        edge = ndimage.binary_dilation(edge, iterations=noise.edge_band_px - 1)
    return edge & np.isfinite(z_m)


def _bernoulli_indices(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    """Sorted indices of the successes among n independent trials of probability p.

    Drawn as geometric gaps between successes: the same law as `rng.random(n) < p`, with about
    n p draws instead of n.
    """
    expected = n * p
    gaps = rng.geometric(p, int(expected + 6.0 * np.sqrt(expected) + 16))
    positions = np.cumsum(gaps) - 1
    while positions[-1] < n:
        more = rng.geometric(p, int(expected / 4 + 16))
        positions = np.concatenate([positions, positions[-1] + np.cumsum(more)])
    return positions[positions < n]


def apply_noise(
    z_true_m: np.ndarray,
    cos_incidence: np.ndarray,
    lit: np.ndarray,
    noise: SensorNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """Turn one ideal depth image into what the sensor reports.

    Parameters
    ----------
    z_true_m : (H, W) float32, optical depth in metres, inf where no surface is hit.
    cos_incidence : (H, W) float32, |cos| of the angle between ray and surface normal.
    lit : (H, W) bool, whether the projector reaches the surface seen in the pixel.

    Returns
    -------
    depth_m : (H, W) float32, metres; 0 marks a missing pixel.
    """
    z = np.asarray(z_true_m, dtype=np.float32)
    valid = np.isfinite(z) & (z > 0) & lit
    if noise.max_incidence_deg < 90.0:
        valid &= cos_incidence >= np.float32(np.cos(np.deg2rad(noise.max_incidence_deg)))
    if noise.edge_band_px > 0:
        edge = np.flatnonzero(_edge_pixels(z, noise))
        dropped = edge[rng.random(edge.size, dtype=np.float32) < noise.edge_dropout_prob]
        valid.reshape(-1)[dropped] = False
    if noise.speckle_fraction > 0:
        valid.reshape(-1)[_bernoulli_indices(rng, z.size, noise.speckle_fraction)] = False
    z = np.where(valid, z, np.float32(1.0))
    if noise.axial_sigma_base_m > 0 or noise.axial_sigma_quad_per_m > 0:
        sigma_m = noise.axial_sigma_m(z).astype(np.float32, copy=False)
        sigma_m *= rng.standard_normal(z.shape, dtype=np.float32)
        z += sigma_m
    if noise.disparity_subpixel > 0:
        fb_sub = np.float32(noise.disparity_focal_px * noise.baseline_m * noise.disparity_subpixel)
        disparity = np.rint(fb_sub / np.maximum(z, np.float32(1e-3)))
        valid &= disparity > 0
        with np.errstate(divide="ignore"):
            z = np.asarray(fb_sub / disparity, dtype=np.float32)
    valid &= (z >= noise.min_range_m) & (z <= noise.max_range_m) & (z > 0)
    return np.where(valid, z, np.float32(0.0))
