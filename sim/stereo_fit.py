"""Stereo depth's errors without rendering the pair: the ray-cast band through a model fitted to ``sim.stereo``.

A mission's ``camera: {model: stereo_fit}``. Rendering and matching a stereo pair (``sim.stereo``) costs
about 340 ray-cast bands a frame (``bench/stereo_bench.py``): too slow to train with. This camera gives
what the bench measured of it, from the exact band: each pixel's depth ``Z`` becomes the disparity
``d = f B / Z`` of the stereo pair (``f`` the pair's focal length in its pixels, ``B`` the mission's
``baseline_m``), plus Gaussian noise of ``DISPARITY_STD_PX`` (after the band's pooling), and back to depth:
so the error grows with the square of the range, and a far surface whose noisy disparity falls below the
band's range reads the range (a hole), as a stereo band's do beyond about 15 m. ``HOLE_FRACTION`` of the
pixels are holes anywhere (occlusion borders, texture the matcher misses). The sky stays the range.

Fitted to the bench's 192 street views (``results/stereo/bench.json``, 9.5 cm baseline): SGBM's band
median relative error 1.6 / 3.3 / 6.3 / 10.8 % at 2-5 / 5-10 / 10-15 / 15-20 m, a disparity error of
0.19-0.26 px (the median of a Gaussian's magnitude is 0.674 of its std dev); this model's figures sit
beside SGBM's in the same bench run: 2.9 % within 10 m against 2.7 %, 6.9 % at 15-20 m against 10.8 %
(its far holes take the tail there), 18 % holes at 15-20 m in both. What it leaves out: errors correlated
over a surface, blurred
edges, cables lost at distance. It is a training camera: evaluate with ``stereo``.

Counter-based (``sim.kernels`` hash) from the frame's key: the same frame, the same errors.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from sim.kernels import JIT, uniform

DISPARITY_STD_PX = 0.2
"""The disparity error of a band pixel, std dev, in pixels of the stereo pair (``sim.stereo.StereoModel``)."""
HOLE_FRACTION = 0.002
"""Pixels that read the range wherever they are (SGBM's band: 0.2-0.3 % within 15 m)."""
STEREO_FIT_SALT = np.uint64(0xBB67AE8584CAA73B)
"""Mixed into a frame's key so that this camera's draws are not the ray-cast noise's."""


@nb.njit(**JIT)
def _stereo_fit(band, keys, fb_px_m, std_px, hole_fraction, max_range):
    n_cams, rows, cols = band.shape
    far_d = fb_px_m / max_range
    for n in range(n_cams):
        key = keys[n] ^ STEREO_FIT_SALT
        for r in range(rows):
            for c in range(cols):
                z = band[n, r, c]
                if z >= max_range:
                    continue
                i = np.uint64(3 * (r * cols + c))
                if uniform(key, i) < hole_fraction:
                    band[n, r, c] = max_range
                    continue
                u1 = uniform(key, i + np.uint64(1))
                u2 = uniform(key, i + np.uint64(2))
                eps = math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)
                d = fb_px_m / max(z, 1e-3) + std_px * eps
                band[n, r, c] = max_range if d <= far_d else min(fb_px_m / d, max_range)


def stereo_fit_band(exact: np.ndarray, keys: np.ndarray, focal_px: float, baseline_m: float, max_range_m: float,
                    std_px: float = DISPARITY_STD_PX, hole_fraction: float = HOLE_FRACTION) -> np.ndarray:
    """In place and returned: the exact bands ``exact`` (N, rows, cols) float32 metres as the stereo camera of
    focal length ``focal_px`` (its pair's pixels) and ``baseline_m`` would see them, drawn from the frames'
    keys ``keys`` (N,) uint64."""
    if exact.ndim != 3 or exact.dtype != np.float32:
        raise ValueError(f"expected (N, rows, cols) float32 bands, got {exact.shape} {exact.dtype}")
    _stereo_fit(exact, np.ascontiguousarray(keys, dtype=np.uint64), float(focal_px * baseline_m), float(std_px),
                float(hole_fraction), float(max_range_m))
    return exact
