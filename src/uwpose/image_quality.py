"""Full-reference image quality: PSNR and SSIM, over a whole image or a pixel mask.

SSIM is Wang et al. (IEEE TIP 2004) with its standard settings: an 11 x 11 Gaussian
window of sigma 1.5, K1 = 0.01, K2 = 0.03, dynamic range 255, population (not sample)
variances, computed per colour channel and averaged, as scikit-image's
``structural_similarity(..., gaussian_weights=True, use_sample_covariance=False)`` does.
scikit-image is not a dependency, so the local statistics are OpenCV Gaussian filters
(tests/test_synthesize.py checks the result against an independent implementation).
Over a mask, the SSIM map is averaged over the masked pixels whose whole window lies
inside the image.
"""

from __future__ import annotations

import cv2
import numpy as np

SSIM_WINDOW = 11
SSIM_SIGMA = 1.5
SSIM_K1, SSIM_K2 = 0.01, 0.03
DATA_RANGE = 255.0


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio (dB, peak 255) of two uint8 images over ``mask`` (every
    channel of the masked pixels); inf when they agree exactly there, nan for an empty mask."""
    diff = a.astype(np.float64) - b.astype(np.float64)
    sq = diff**2 if diff.ndim == 2 else (diff**2).mean(axis=-1)
    if mask is not None:
        sq = sq[mask.astype(bool)]
    if sq.size == 0:
        return float("nan")
    mse = float(sq.mean())
    return float("inf") if mse == 0.0 else float(10.0 * np.log10(DATA_RANGE**2 / mse))


def ssim_map(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel SSIM (H, W), averaged over the colour channels."""
    x = np.atleast_3d(a).astype(np.float64)
    y = np.atleast_3d(b).astype(np.float64)
    c1, c2 = (SSIM_K1 * DATA_RANGE) ** 2, (SSIM_K2 * DATA_RANGE) ** 2

    def blur(img: np.ndarray) -> np.ndarray:
        out = cv2.GaussianBlur(
            img, (SSIM_WINDOW, SSIM_WINDOW), SSIM_SIGMA, borderType=cv2.BORDER_REFLECT
        )
        return out.reshape(img.shape)

    mu_x, mu_y = blur(x), blur(y)
    var_x = blur(x * x) - mu_x**2
    var_y = blur(y * y) - mu_y**2
    cov = blur(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * cov + c2)
    den = (mu_x**2 + mu_y**2 + c1) * (var_x + var_y + c2)
    return (num / den).mean(axis=-1)


def ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean SSIM over the pixels whose window lies inside the image (and inside ``mask``)."""
    values = ssim_map(a, b)
    inner = np.zeros(values.shape, dtype=bool)
    pad = (SSIM_WINDOW - 1) // 2
    inner[pad:-pad, pad:-pad] = True
    if mask is not None:
        inner &= mask.astype(bool)
    return float(values[inner].mean()) if inner.any() else float("nan")
