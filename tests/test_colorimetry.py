"""phongkit.colorimetry: Sharma et al.'s CIEDE2000 test pairs, and colour-science's values."""

from __future__ import annotations

import numpy as np
import pytest

from phongkit import colorimetry

#: From Sharma, Wu and Dalal (2005), Table 1: L*a*b* pairs and their CIEDE2000.
SHARMA_PAIRS = [
    ((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
    ((50.0, 3.1571, -77.2803), (50.0, 0.0, -82.7485), 2.8615),
    ((50.0, 2.8361, -74.0200), (50.0, 0.0, -82.7485), 3.4412),
    ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
    ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
    ((50.0, 2.5, 0.0), (61.0, -5.0, 29.0), 22.8977),
]


def test_ciede2000_reproduces_sharmas_table():
    lab_1, lab_2, expected = (np.array(column) for column in zip(*SHARMA_PAIRS))
    assert np.abs(colorimetry.delta_e2000(lab_1, lab_2) - expected).max() < 5e-5
    assert np.abs(colorimetry.delta_e2000(lab_2, lab_1) - expected).max() < 5e-5  # symmetric


def test_identical_colours_differ_by_exactly_zero():
    lab = colorimetry.srgb_to_lab(np.random.default_rng(0).random((64, 3)))
    assert (colorimetry.delta_e2000(lab, lab) == 0).all()


@pytest.fixture(scope="module")
def colour():
    colour = pytest.importorskip("colour")
    with colour.domain_range_scale("reference"):
        yield colour


def test_lab_and_srgb_encoding_match_colour_science(colour):
    rng = np.random.default_rng(1)
    rgb = rng.random((4000, 3)) * rng.choice([1e-3, 0.1, 1.0, 3.0], (4000, 1))
    rgb[:40] = rgb[:40, :1]  # greys
    rgb[40:50] = 0.0
    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    theirs = colour.XYZ_to_Lab(colour.RGB_to_XYZ(rgb, "sRGB", apply_cctf_decoding=False), white)
    assert np.abs(colorimetry.srgb_to_lab(rgb) - theirs).max() < 1e-10
    display = np.clip(rgb, 0, 1)
    assert np.abs(colorimetry.srgb_encode(display)
                  - colour.cctf_encoding(display, function="sRGB")).max() < 1e-12


def test_ciede2000_matches_colour_science(colour):
    rng = np.random.default_rng(2)
    n = 20000
    lab_1 = np.stack([rng.uniform(0, 100, n), rng.uniform(-128, 128, n),
                      rng.uniform(-128, 128, n)], axis=-1)
    lab_2 = lab_1 + rng.normal(0, 5, lab_1.shape)
    lab_2[:2000, 1:] = -lab_1[:2000, 1:]  # opposite hues: the 180-degree branches
    lab_2[2000:3000, 1:] = 0.0  # achromatic against chromatic
    lab_1[3000:3500, 1:] = lab_2[3000:3500, 1:] = 0.0  # both achromatic
    theirs = colour.delta_E(lab_1, lab_2, method="CIE 2000")
    assert np.abs(colorimetry.delta_e2000(lab_1, lab_2) - theirs).max() < 1e-10
