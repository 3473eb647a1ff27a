"""Colorimetry for the metrics, in numpy: sRGB encoding, linear sRGB -> CIE XYZ -> CIE
L*a*b* (D65) and the CIEDE2000 colour difference (Sharma, Wu and Dalal 2005).

These are the formulas colour-science evaluates for ``cctf_encoding(..., "sRGB")``,
``RGB_to_XYZ(..., "sRGB")``, ``XYZ_to_Lab(..., D65)`` and ``delta_E(..., "CIE 2000")``,
with its constants; the tests hold them to it (1e-10). Written out because importing
colour-science takes about a second, the largest fixed cost of a comparison after the
renders.
"""

from __future__ import annotations

import numpy as np

#: Linear sRGB -> CIE XYZ (IEC 61966-2-1, the 4-digit matrix colour-science uses).
SRGB_TO_XYZ = np.array([[0.4124, 0.3576, 0.1805],
                        [0.2126, 0.7152, 0.0722],
                        [0.0193, 0.1192, 0.9505]])
#: CIE 1931 2 degree chromaticity of D65.
D65_XY = (0.3127, 0.3290)


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (inverse EOTF) of linear values in [0, 1]."""
    linear = np.asarray(linear, dtype=np.float64)
    curved = 1.055 * np.power(np.maximum(linear, 0.0031308), 1 / 2.4) - 0.055
    return np.where(linear <= 0.0031308, 12.92 * linear, curved)


def srgb_to_lab(rgb: np.ndarray, white_xy: tuple[float, float] = D65_XY) -> np.ndarray:
    """Linear sRGB (...x3) -> CIE L*a*b* (L* of the white Y = 1 is 100)."""
    xyz = np.asarray(rgb, dtype=np.float64) @ SRGB_TO_XYZ.T
    x, y = white_xy
    white = np.array([x / y, 1.0, (1 - x - y) / y])
    t = xyz / white
    epsilon, kappa = 216 / 24389, 24389 / 27
    f = np.where(t > epsilon, np.cbrt(t), (kappa * t + 16) / 116)
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    return np.stack([116 * fy - 16, 500 * (fx - fy), 200 * (fy - fz)], axis=-1)


def delta_e2000(lab_1: np.ndarray, lab_2: np.ndarray) -> np.ndarray:
    """CIEDE2000 between two L*a*b* arrays (...x3), k_L = k_C = k_H = 1."""
    L1, a1, b1 = np.moveaxis(np.asarray(lab_1, dtype=np.float64), -1, 0)
    L2, a2, b2 = np.moveaxis(np.asarray(lab_2, dtype=np.float64), -1, 0)

    # ---------------- a* rescaled by the chroma of the pair: C', h' ----------------
    C_bar7 = ((np.hypot(a1, b1) + np.hypot(a2, b2)) / 2) ** 7
    G = 0.5 * (1 - np.sqrt(C_bar7 / (C_bar7 + 25.0**7)))
    a1p, a2p = (1 + G) * a1, (1 + G) * a2
    C1p, C2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p = np.degrees(np.arctan2(b1, a1p)) % 360
    h2p = np.degrees(np.arctan2(b2, a2p)) % 360
    chromatic = C1p * C2p != 0

    # ---------------- differences ----------------
    dLp, dCp = L2 - L1, C2p - C1p
    dh = h2p - h1p
    dhp = np.where(dh > 180, dh - 360, np.where(dh < -180, dh + 360, dh))
    dhp = np.where(chromatic, dhp, 0)
    dHp = 2 * np.sqrt(C1p * C2p) * np.sin(np.radians(dhp / 2))

    # ---------------- means and weights ----------------
    L_bar, C_bar = (L1 + L2) / 2, (C1p + C2p) / 2
    h_sum = h1p + h2p
    h_bar = np.where(np.abs(h1p - h2p) <= 180, h_sum / 2,
                     np.where(h_sum < 360, (h_sum + 360) / 2, (h_sum - 360) / 2))
    h_bar = np.where(chromatic, h_bar, h_sum)
    T = (1 - 0.17 * np.cos(np.radians(h_bar - 30)) + 0.24 * np.cos(np.radians(2 * h_bar))
         + 0.32 * np.cos(np.radians(3 * h_bar + 6)) - 0.20 * np.cos(np.radians(4 * h_bar - 63)))
    d_theta = 30 * np.exp(-(((h_bar - 275) / 25) ** 2))
    C_bar7 = C_bar**7
    R_C = 2 * np.sqrt(C_bar7 / (C_bar7 + 25.0**7))
    S_L = 1 + 0.015 * (L_bar - 50) ** 2 / np.sqrt(20 + (L_bar - 50) ** 2)
    S_C = 1 + 0.045 * C_bar
    S_H = 1 + 0.015 * C_bar * T
    R_T = -np.sin(np.radians(2 * d_theta)) * R_C

    dL, dC, dH = dLp / S_L, dCp / S_C, dHp / S_H
    return np.sqrt(dL**2 + dC**2 + dH**2 + R_T * dC * dH)
