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
    with np.errstate(invalid="ignore"):
        for a, b in ((z_m[:, :-1], z_m[:, 1:]), (z_m[:-1, :], z_m[1:, :])):
            jump = np.abs(a - b) > noise.edge_jump_rel * np.minimum(a, b)
            edge[: a.shape[0], : a.shape[1]] |= jump
            edge[-a.shape[0] :, -a.shape[1] :] |= jump
    if noise.edge_band_px > 1:
        edge = ndimage.binary_dilation(edge, iterations=noise.edge_band_px - 1)
    return edge & np.isfinite(z_m)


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
    z = z_true_m.astype(np.float64)
    hit = np.isfinite(z) & (z > 0)
    valid = hit & lit
    if noise.max_incidence_deg < 90.0:
        valid &= cos_incidence >= np.cos(np.deg2rad(noise.max_incidence_deg))
    if noise.edge_band_px > 0:
        valid &= ~(_edge_pixels(z, noise) & (rng.random(z.shape) < noise.edge_dropout_prob))
    if noise.speckle_fraction > 0:
        valid &= rng.random(z.shape) >= noise.speckle_fraction
    z = np.where(hit, z, 1.0)
    z = z + noise.axial_sigma_m(z) * rng.standard_normal(z.shape)
    if noise.disparity_subpixel > 0:
        fb = noise.disparity_focal_px * noise.baseline_m
        with np.errstate(divide="ignore"):
            disparity = np.round(fb / np.maximum(z, 1e-3) * noise.disparity_subpixel)
            z = np.where(disparity > 0, fb * noise.disparity_subpixel / disparity, 0.0)
    valid &= (z >= noise.min_range_m) & (z <= noise.max_range_m) & (z > 0)
    return np.where(valid, z, 0.0).astype(np.float32)
