"""HDR-FLIP (Andersson et al. 2020, 2021) in numpy, with the reference's half done once.

HDR-FLIP compares a test image with a reference the way a viewer flipping between them
would see it: both are exposed at a range of exposures, tone-mapped to LDR, and at each
exposure LDR-FLIP runs a colour pipeline (spatial contrast sensitivity filters in YyCxCz,
Hunt-adjusted CIELab, HyAB distance, redistributed to [0, 1]) and a feature pipeline
(edges and points of the luminance); the per-pixel error is the maximum over exposures.
Everything but the last step is computed for each image on its own, so
:class:`FlipReference` does the reference's half once, for every exposure, and
:meth:`FlipReference.evaluate` only the test's.

The result reproduces flip-evaluator's HDR mode (``flip_evaluator.evaluate(ref, test,
"HDR", parameters={"startExposure": start, "stopExposure": stop})``, version 1.7, CPU):
the ACES tone mapper, its default pixels per degree (:data:`DEFAULT_PPD`), its number of
exposures and their spacing, its filters and their normalisation, clamp-to-edge
boundaries, its float32 arithmetic (constants, exposures and tone mapping are bitwise its
own) and its mean (a float32 sum in row order). Filters and colour transforms round
differently: measured, maps agree to 3e-5 and means to 6e-6 (tests/test_flip.py), the
size of flip-evaluator's own float32 error against a float64 evaluation (the feature
term's square root amplifies rounding where two images barely differ). How (float32,
per exposure):

1. exposures: ``n = max(2, ceil(stop - start))``, ``e_i = start + i (stop - start) /
   (n - 1)``; the image times ``2^e_i``, ACES-fitted tone curve, clamped to [0, 1];
2. linear RGB -> XYZ (D65) -> YyCxCz; the spatial filters: Gaussians in the frequency
   domain (a, b per channel), a sum of two for Cz, sampled at ``1/ppd`` degree over
   ``ceil(3 sqrt(0.04 / (2 pi^2)) ppd)`` pixels each side; Y and Cx normalised to sum 1,
   Cz's pair so its 2-D sum is 1; applied separably, x then y, clamp to edge;
3. back to linear RGB, clamped to [0, 1], -> CIELab, Hunt adjustment (a, b times
   0.01 L), HyAB distance ``|dL| + sqrt(da^2 + db^2)``, to the power 0.7, redistributed:
   [0, 0.4 cmax] -> [0, 0.95] and the rest -> (0.95, 1], cmax the distance of green
   to blue;
4. features on the luminance ``(Y + 16) / 116``: first and second derivatives of a
   Gaussian of std ``0.5 * 0.082 * ppd`` pixels (over ``ceil(3 std)`` pixels each side;
   positive and negative weights each normalised to 1), edge and point magnitudes
   ``sqrt(dx^2 + dy^2)``; feature difference ``(max(|d edge|, |d point|) / sqrt 2)^0.5``;
5. LDR-FLIP ``colour^(1 - feature)``; HDR-FLIP the per-pixel maximum over exposures;
   the mean is float32, summed in row order, as flip-evaluator's.

The filters run as matrix products (BLAS): a 1-D correlation with clamped ends is a
banded Toeplitz matrix, applied tile by tile to the edge-padded image, along x and then
along y. The reference's arrays are computed once and kept (5 floats per pixel and
exposure: 9 MB at 256x256 with 7 exposures). A test's exposures are independent until
the per-pixel maximum, which is exact in any order: they are evaluated on
:func:`set_threads` threads at once (default: the cores this process may use; numpy
and BLAS let go of the GIL), each with scratch arrays of its own, reused from one test to
the next. Measured at 256x256 on 2 cores: 12 tests 0.45-0.63 s on 2 threads against
0.68-1.13 s on one, the same numbers bit for bit.

HDR-FLIP is a function of its two images, so what was computed is kept, by content: a
reference remembers its recent scores by the test image's digest, and
:meth:`FlipReference.of` hands out the reference made last for the same image and
settings. The points of a sweep share their reference, and most of their ladder's rungs
that do not depend on the swept setting (the path-traced ones; the fitted ambients, in an
ambient sweep): those are scored once per process, not once per point.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided

from phongkit.errors import ImageMismatchError, PhongkitError

__all__ = ["DEFAULT_PPD", "FlipReference", "exposures", "hdr_flip"]

_F32 = np.float32


def _f(value: float) -> np.float32:
    return _F32(value)


def _powf(x: float, y: float) -> np.float32:
    """``powf(x, y)`` as C computes it (correctly rounded, via float64)."""
    return _F32(float(x) ** float(y))


# ------------------------------------------------------------------ FLIP's constants
# Each one is computed the way flip-evaluator's C++ (FLIP.h) computes it, in float32.

_PI = _f(3.14159265358979)
_PI_SQ = _PI * _PI

#: flip-evaluator's default pixels per degree: a 0.7 m wide, 3840 pixel monitor seen from
#: 0.7 m, ``0.7 * (3840 / 0.7) * (pi / 180)`` in float32 = 67.0206451...
DEFAULT_PPD = float(_f(0.7) * (_f(3840.0) / _f(0.7)) * (_PI / _f(180.0)))

# the colour metric: exponent qc, cut-off pc, target pt; the feature width w (its
# exponent qf = 0.5 is a square root)
_GQC, _GPC, _GPT, _GW = _f(0.7), _f(0.4), _f(0.95), _f(0.082)

# contrast sensitivity Gaussians in the frequency domain (a1 exp(-b1..) + a2 exp(-b2..)),
# for Y, Cx, Cz; only Cz has a second one
_A1, _B1 = (_f(1.0), _f(1.0), _f(34.1)), (_f(0.0047), _f(0.0053), _f(0.04))
_A2, _B2 = (_f(0.0), _f(0.0), _f(13.5)), (_f(1e-5), _f(1e-5), _f(0.025))

# ACES filmic fit (Narkowicz), with 0.6 of pre-exposure cancelled into the coefficients:
# (c^2 t0 + c t1 + t2) / (c^2 t3 + c t4 + t5), t2 = 0
_ACES = (_f(0.6) * _f(0.6) * _f(2.51), _f(0.6) * _f(0.03), _f(0.6) * _f(0.6) * _f(2.43),
         _f(0.6) * _f(0.59), _f(0.14))

_RGB_TO_XYZ = np.array(
    [[_f(10135552.0) / _f(24577794.0), _f(8788810.0) / _f(24577794.0),
      _f(4435075.0) / _f(24577794.0)],
     [_f(2613072.0) / _f(12288897.0), _f(8788810.0) / _f(12288897.0),
      _f(887015.0) / _f(12288897.0)],
     [_f(1425312.0) / _f(73733382.0), _f(8788810.0) / _f(73733382.0),
      _f(70074185.0) / _f(73733382.0)]], dtype=np.float64)
_XYZ_TO_RGB = np.array([[3.241003275, -1.537398934, -0.498615861],
                        [-0.969224334, 1.875930071, 0.041554224],
                        [0.055639423, -0.204011202, 1.057148933]],
                       dtype=_F32).astype(np.float64)
_WHITE = np.array([0.950428545, 1.0, 1.088900371], dtype=_F32).astype(np.float64)  # D65
_INV_WHITE = np.array([1.052156925, 1.0, 0.918357670], dtype=_F32).astype(np.float64)

# CIELab's f(t): t^(1/3) above delta^3, the tangent there below
_DELTA = _f(6.0) / _f(29.0)
_DELTA_CUBE = _DELTA * (_DELTA * _DELTA)
_LAB_SLOPE = _f(1.0) / (_f(3.0) * (_DELTA * _DELTA))
_LAB_OFFSET = _f(4.0) / _f(29.0)

# the affine colour transforms, folded (float64, then float32): linear RGB -> YyCxCz,
# YyCxCz -> linear RGB, linear RGB -> (f's argument) X/Xn, Y/Yn, Z/Zn, f -> L, a, b
_TO_YCC = np.array([116.0 * _RGB_TO_XYZ[1],
                    500.0 * (_INV_WHITE[0] * _RGB_TO_XYZ[0] - _RGB_TO_XYZ[1]),
                    200.0 * (_RGB_TO_XYZ[1] - _INV_WHITE[2] * _RGB_TO_XYZ[2])])
_YCC_TO_XYZ = np.array([[_WHITE[0] / 116.0, _WHITE[0] / 500.0, 0.0],
                        [1.0 / 116.0, 0.0, 0.0],
                        [_WHITE[2] / 116.0, 0.0, -_WHITE[2] / 200.0]])
_YCC_TO_RGB = _XYZ_TO_RGB @ _YCC_TO_XYZ
_YCC_TO_RGB_OFFSET = _XYZ_TO_RGB @ (np.array([_WHITE[0], 1.0, _WHITE[2]]) * 16.0 / 116.0)
_RGB_TO_XYZN = _INV_WHITE[:, None] * _RGB_TO_XYZ
_F_TO_LAB = np.array([[0.0, 116.0, 0.0], [500.0, -500.0, 0.0], [0.0, 200.0, -200.0]])
_TO_YCC, _YCC_TO_RGB, _RGB_TO_XYZN, _F_TO_LAB = (
    m.astype(_F32) for m in (_TO_YCC, _YCC_TO_RGB, _RGB_TO_XYZN, _F_TO_LAB))
_YCC_TO_RGB_OFFSET = _YCC_TO_RGB_OFFSET.astype(_F32)[:, None]


def _lab_hunt_scalar(rgb: Sequence[float]) -> tuple[np.float32, np.float32, np.float32]:
    """Hunt-adjusted CIELab of one linear RGB colour, operation for operation as FLIP."""
    m = _RGB_TO_XYZ.astype(_F32)
    xyz = [(m[i, 0] * _f(rgb[0]) + m[i, 1] * _f(rgb[1])) + m[i, 2] * _f(rgb[2])
           for i in range(3)]
    t = [xyz[i] * _f(_INV_WHITE[i]) for i in range(3)]
    f = [_powf(v, _f(1.0) / _f(3.0)) if v > _DELTA_CUBE else _LAB_SLOPE * v + _LAB_OFFSET
         for v in t]
    L = _f(116.0) * f[1] - _f(16.0)
    a, b = _f(500.0) * (f[0] - f[1]), _f(200.0) * (f[1] - f[2])
    return L, _f(0.01) * L * a, _f(0.01) * L * b


def _max_distance() -> np.float32:
    """cmax: the HyAB distance of green to blue (Hunt-adjusted), to the power qc."""
    g, b = _lab_hunt_scalar((0.0, 1.0, 0.0)), _lab_hunt_scalar((0.0, 0.0, 1.0))
    hyab = abs(g[0] - b[0]) + _f(math.sqrt((g[1] - b[1]) ** 2 + (g[2] - b[2]) ** 2))
    return _powf(hyab, _GQC)


_CMAX = _max_distance()
_PCCMAX = _GPC * _CMAX
# the redistribution as min of its two lines (continuous, concave: the lower one applies)
_LOW_SLOPE = _GPT / _PCCMAX
_HIGH_SLOPE = (_f(1.0) - _GPT) / (_CMAX - _PCCMAX)
_HIGH_OFFSET = _GPT - _PCCMAX * _HIGH_SLOPE
_FEATURE_NORM = _f(1.0) / _f(math.sqrt(2.0))


# ------------------------------------------------------------------------ filters


def _gaussian_ab(x2: np.float32, a: np.float32, b: np.float32, sqrt: bool) -> np.float32:
    """FLIP's frequency-domain Gaussian ``a sqrt(pi / b) exp(-pi^2 x^2 / b)`` (``sqrt``: the
    square root of its amplitude, one factor of a separated 2-D Gaussian)."""
    amplitude = a * _f(math.sqrt(_PI / b))
    if sqrt:
        amplitude = _f(math.sqrt(amplitude))
    return amplitude * _F32(math.exp(float((-_PI_SQ * x2) / b)))


def _spatial_kernels(ppd: np.float32) -> np.ndarray:
    """FLIP's spatial filters (4, 2r+1): Y, Cx, and Cz's two separated Gaussians."""
    max_b = max(*_B1, *_B2)
    r = int(math.ceil(_f(3.0) * _f(math.sqrt(max_b / (_f(2.0) * _PI_SQ))) * ppd))
    dx = _f(1.0) / ppd
    kernels = np.zeros((4, 2 * r + 1), _F32)
    for i in range(2 * r + 1):
        x = _f(i - r) * dx
        x2 = x * x
        kernels[:, i] = (_gaussian_ab(x2, _A1[0], _B1[0], False),
                         _gaussian_ab(x2, _A1[1], _B1[1], False),
                         _gaussian_ab(x2, _A1[2], _B1[2], True),
                         _gaussian_ab(x2, _A2[2], _B2[2], True))
    sums = [_f(0.0)] * 4
    for i in range(2 * r + 1):  # float32, in order, as FLIP
        sums = [s + v for s, v in zip(sums, kernels[:, i])]
    kernels[0] *= _f(1.0) / sums[0]
    kernels[1] *= _f(1.0) / sums[1]
    kernels[2:] *= _f(1.0) / _f(math.sqrt(sums[2] * sums[2] + sums[3] * sums[3]))
    return kernels


def _feature_kernels(ppd: np.float32) -> np.ndarray:
    """FLIP's feature filters (3, 2r+1): a Gaussian (sum 1) and its first and second
    derivatives (positive and negative weights each summing to 1 and -1)."""
    std = _f(0.5) * _GW * ppd
    r = int(math.ceil(_f(3.0) * std))
    kernels = np.zeros((3, 2 * r + 1), _F32)
    g_sum, d_pos, d_neg, dd_pos, dd_neg = (_f(0.0),) * 5
    for i in range(2 * r + 1):
        x = _f(i - r)
        g = _F32(math.exp(float(-(x * x) / (_f(2.0) * std * std))))
        dg = -x * g
        ddg = ((x * x) / (std * std) - _f(1.0)) * g
        g_sum += g
        d_pos, d_neg = (d_pos + dg, d_neg) if dg > 0 else (d_pos, d_neg - dg)
        dd_pos, dd_neg = (dd_pos + ddg, dd_neg) if ddg > 0 else (dd_pos, dd_neg - ddg)
        kernels[:, i] = (g, dg, ddg)
    kernels[0] /= g_sum
    kernels[1] /= np.where(kernels[1] > 0, d_pos, d_neg)
    kernels[2] /= np.where(kernels[2] > 0, dd_pos, dd_neg)
    return kernels


# The filters and colour transforms are matrix products (BLAS), each kept small: OpenBLAS
# (0.3.31) runs products from a few 1e5 multiply-adds on all cores, which gains little
# here and, with any other process busy, makes every product wait for a descheduled
# thread (measured: 8 evaluations at 256x256 took 2.4 s instead of 0.4 s with one of the
# two cores busy). Products of at most 16 x 36 x 512 stayed on one thread.

#: outputs per band-matrix product along the filtered axis
_TILE = 16
#: most outputs per product across it (so each is <= 16 x 36 x 512 multiply-adds)
_MAX_COLUMNS = 512


def _tile(n: int) -> tuple[int, int]:
    """(tile, tiles) covering ``n`` outputs with tiles of at most :data:`_TILE`, as evenly
    as possible (tiles x tile = n when _TILE divides n or n <= _TILE)."""
    tiles = -(-n // _TILE)
    return -(-n // tiles), tiles


def _band(kernel: np.ndarray, tile: int) -> np.ndarray:
    """(tile, tile + 2r): ``band @ window`` is ``out[j] = sum_i w[i] window[j + i]`` for a
    window of tile + 2r rows, ``kernel`` (2r+1,) = w."""
    band = np.zeros((tile, tile + len(kernel) - 1), _F32)
    rows = np.arange(tile)
    for i, w in enumerate(kernel):
        band[rows, rows + i] = w
    return band


def _colour(matrix: np.ndarray, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``matrix`` (3, 3) times ``x`` (3, n) into ``out``, in small products."""
    step = 1 << 14
    for i in range(0, x.shape[1], step):
        np.matmul(matrix, x[:, i:i + step], out=out[:, i:i + step])
    return out


class _Scratch:
    """Arrays by name, reused from one call to the next. numpy takes a fresh array of
    128 KiB or more from the OS, and touching it costs a page fault per 4 KiB (measured:
    a quarter of an evaluation at 256x256)."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def __call__(self, name: str, shape: tuple[int, ...], dtype: type = _F32) -> np.ndarray:
        array = self._arrays.get(name)
        if array is None or array.shape != shape or array.dtype != dtype:
            array = self._arrays[name] = np.empty(shape, dtype)
        return array


def _fresh(name: str, shape: tuple[int, ...], dtype: type = _F32) -> np.ndarray:
    """A new array (what :class:`_Scratch` hands out, for results that are kept)."""
    return np.empty(shape, dtype)


class _ThreadScratch(threading.local):
    """A :class:`_Scratch` per thread (each evaluates its exposures in arrays of its own)."""

    def __init__(self) -> None:
        self.scratch = _Scratch()


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


_threads = available_cores()
_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def _forget_pool() -> None:
    """In a forked child the pool's threads are gone: start a new pool when needed."""
    global _pool, _pool_lock
    _pool, _pool_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def set_threads(count: int) -> None:
    """Evaluate a test's exposures on ``count`` threads at once (a sweep's worker process
    gives it its share of the host's cores, as to Dr.Jit)."""
    global _threads, _pool
    count = max(1, int(count))
    with _pool_lock:
        if count != _threads and _pool is not None:
            _pool.shutdown(wait=False)
            _pool = None
        _threads = count


def _map(work, items: list) -> list:  # noqa: ANN001 - a function of one item
    """``[work(item) for item in items]``, on the :func:`set_threads` threads."""
    global _pool
    if _threads == 1 or len(items) < 2:
        return [work(item) for item in items]
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(_threads, thread_name_prefix="phongkit-flip")
        pool = _pool
    return list(pool.map(work, items))


class _Filters:
    """FLIP's 1-D filters at one ppd, zero-padded to one radius, and their band matrices
    (cached by tile). Kernels by name: ``Y``, ``Cx``, ``Cz1``, ``Cz2`` (spatial) and
    ``g``, ``dg``, ``ddg`` (features); ``*/116`` is a feature kernel divided by 116:
    applied to YyCxCz's Y it gives the kernel's response to the luminance
    ``(Y + 16) / 116`` that FLIP detects features on (the derivatives do not see the
    offset, and the Gaussian's output only feeds derivatives)."""

    def __init__(self, ppd: np.float32) -> None:
        spatial, feature = _spatial_kernels(ppd), _feature_kernels(ppd)
        self.radius = max(spatial.shape[1], feature.shape[1]) // 2
        names = ("Y", "Cx", "Cz1", "Cz2", "g", "dg", "ddg")
        self.kernels = {name: np.pad(w, self.radius - len(w) // 2)
                        for name, w in zip(names, [*spatial, *feature])}
        for name in ("g", "dg", "ddg"):
            self.kernels[name + "/116"] = self.kernels[name] / _f(116.0)
        self._bands: dict[tuple[str, int, bool], np.ndarray] = {}

    def band(self, name: str, tile: int, along_x: bool = False) -> np.ndarray:
        """:func:`_band` of the named kernel (``along_x``: transposed, for
        ``window @ band``)."""
        key = (name, tile, along_x)
        if key not in self._bands:
            band = _band(self.kernels[name], tile)
            self._bands[key] = np.ascontiguousarray(band.T) if along_x else band
        return self._bands[key]

    def along_x(self, src: np.ndarray, names: Sequence[str], out: np.ndarray,
                scratch: _Scratch) -> np.ndarray:
        """Correlate ``src`` (rows, W) along W (ends clamped) with each named kernel,
        into ``out`` (k, rows, tiles x tile); returns ``out[..., :W]``."""
        r = self.radius
        rows, width = src.shape
        tile, tiles = _tile(width)
        padded = scratch("padded x", (rows, tiles * tile + 2 * r))
        padded[:, r:r + width] = src
        padded[:, :r] = src[:, :1]
        padded[:, r + width:] = src[:, -1:]
        s = padded.strides
        windows = as_strided(padded, (tiles, rows, tile + 2 * r), (tile * s[1], *s),
                             writeable=False)
        for name, dst in zip(names, out):
            band = self.band(name, tile, along_x=True)
            dst = as_strided(dst, (tiles, rows, tile), (tile * dst.strides[1], *dst.strides))
            for i in range(0, rows, _MAX_COLUMNS):
                np.matmul(windows[:, i:i + _MAX_COLUMNS], band, out=dst[:, i:i + _MAX_COLUMNS])
        return out[..., :width]

    def along_y(self, groups: Sequence[tuple[np.ndarray, Sequence[str]]], n: int,
                out: np.ndarray, scratch: _Scratch) -> np.ndarray:
        """Correlate along their first axis (length ``n``, ends clamped) each input of
        ``groups`` with each of its named kernels, into ``out`` (k, tiles x tile, N) in
        order (N the product of the inputs' other axes); returns ``out[:, :n]``."""
        r = self.radius
        tile, tiles = _tile(n)
        width = out.shape[2]
        padded = scratch("padded y", (tiles * tile + 2 * r, width))
        s = padded.strides
        windows = as_strided(padded, (tiles, tile + 2 * r, width), (tile * s[0], *s),
                             writeable=False)
        j = 0
        for src, names in groups:
            padded[r:r + n].reshape(src.shape)[...] = src
            padded[:r] = padded[r]
            padded[r + n:] = padded[r + n - 1]
            for name in names:
                band, dst = self.band(name, tile), out[j].reshape(tiles, tile, width)
                for c in range(0, width, _MAX_COLUMNS):
                    cols = slice(c, c + _MAX_COLUMNS)
                    np.matmul(band, windows[:, :, cols], out=dst[:, :, cols])
                j += 1
        return out[:, :n]


@functools.lru_cache(maxsize=8)
def _filters_at(ppd: float) -> _Filters:
    """:class:`_Filters` at ``ppd`` (a float32 value), shared by the references."""
    return _Filters(_f(ppd))


# ------------------------------------------------------------------ the pipeline


def exposures(start: float, stop: float) -> np.ndarray:
    """The exposures (stops, float32) flip-evaluator evaluates for ``(start, stop)``:
    ``n = max(2, ceil(stop - start))`` of them, ``start + i (stop - start) / (n - 1)`` in
    float32 (the last one can miss ``stop`` by a rounding); ``start == stop`` gives two
    equal ones."""
    start32, stop32 = _f(start), _f(stop)
    if not (math.isfinite(start32) and math.isfinite(stop32) and start32 <= stop32):
        raise PhongkitError(
            f"FLIP exposure range must be finite with start <= stop, got ({start}, {stop})")
    n = int(max(_f(2.0), _f(math.ceil(stop32 - start32))))
    step = (stop32 - start32) / _f(n - 1)
    return np.array([start32 + _f(i) * step for i in range(n)], dtype=_F32)


@dataclass
class _Side:
    """What LDR-FLIP needs of one image at each of E exposures: Hunt-adjusted CIELab of
    the filtered image (3, N) and the edge and point magnitudes (N,), N = H E W (images
    (H, E, W): the exposures side by side along each row)."""

    lab: np.ndarray
    edge: np.ndarray
    point: np.ndarray


def _side(image: np.ndarray, scales: np.ndarray, filters: _Filters, scratch: _Scratch,
          keep: bool = False) -> _Side:
    """:class:`_Side` of ``image`` (3, H, W), non-negative float32, at each exposure
    scale (E,), in arrays of ``scratch`` (``keep``: in new arrays)."""
    _, h, w = image.shape
    e = len(scales)
    n = h * e * w
    result = _fresh if keep else scratch
    # exposure and tone mapping, in FLIP's order of operations (bitwise its values)
    shape = (3, h, e, w)
    c = np.multiply(image[:, :, None, :], scales[None, None, :, None],
                    out=scratch("c", shape))
    c2 = np.multiply(c, c, out=scratch("c2", shape))
    t0, t1, t3, t4, t5 = _ACES
    ldr = np.multiply(c2, t0, out=scratch("ldr", shape))
    ldr += np.multiply(c, t1, out=scratch("ldr1", shape))
    den = np.multiply(c2, t3, out=c2)
    den += np.multiply(c, t4, out=c)
    den += t5
    ldr /= den
    np.minimum(ldr, _f(1.0), out=ldr)  # and >= 0, as c is
    ycc = _colour(_TO_YCC, ldr.reshape(3, n), scratch("ycc", (3, n)))
    ycc[0] -= _f(16.0)
    # x: Y (also for the luminance's Gaussian and its two derivatives), Cx, Cz (with
    # each of its two Gaussians); then y
    ycc = ycc.reshape(3, h * e, w)
    tile, tiles = _tile(w)
    x = scratch("x", (7, h * e, tiles * tile))
    filters.along_x(ycc[0], ("Y", "g/116", "dg/116", "ddg/116"), x[:4], scratch)
    filters.along_x(ycc[1], ("Cx",), x[4:5], scratch)
    filters.along_x(ycc[2], ("Cz1", "Cz2"), x[5:], scratch)
    y_y, y_g, y_dg, y_ddg, cx, cz1, cz2 = (a.reshape(h, e, -1)[..., :w] for a in x)
    tile, tiles = _tile(h)
    out = filters.along_y([(y_y, ("Y",)), (cx, ("Cx",)), (cz1, ("Cz1",)), (cz2, ("Cz2",)),
                           (y_dg, ("g",)), (y_ddg, ("g",)), (y_g, ("dg", "ddg"))], h,
                          scratch("y", (8, tiles * tile, e * w)), scratch)
    out = out.reshape(8, n)  # (a copy where the tiles overran the height)
    # filtered YyCxCz -> linear RGB, clamped -> Hunt-adjusted CIELab
    ycc = out[:3]
    ycc[2] += out[3]
    rgb = _colour(_YCC_TO_RGB, ycc, scratch("rgb", (3, n)))
    rgb += _YCC_TO_RGB_OFFSET
    np.clip(rgb, _f(0.0), _f(1.0), out=rgb)
    t = _colour(_RGB_TO_XYZN, rgb, scratch("xyz", (3, n)))
    f = np.cbrt(t, out=rgb)
    low = np.less_equal(t, _DELTA_CUBE, out=scratch("low", (3, n), np.bool_))
    if low.any():
        t *= _LAB_SLOPE
        t += _LAB_OFFSET
        np.copyto(f, t, where=low)
    lab = _colour(_F_TO_LAB, f, result("lab", (3, n)))
    lab[0] -= _f(16.0)
    hunt = np.multiply(lab[0], _f(0.01), out=t[0])
    lab[1] *= hunt
    lab[2] *= hunt
    # edges and points: gradient and second-derivative magnitudes
    dx, ddx, dy, ddy = out[4:]
    edge = np.multiply(dx, dx, out=result("edge", (n,)))
    edge += np.multiply(dy, dy, out=t[1])
    point = np.multiply(ddx, ddx, out=result("point", (n,)))
    point += np.multiply(ddy, ddy, out=t[2])
    return _Side(lab, np.sqrt(edge, out=edge), np.sqrt(point, out=point))


def _error(ref: _Side, test: _Side, scratch: _Scratch) -> np.ndarray:
    """LDR-FLIP (H E W,) of ``test`` against ``ref`` at each of their exposures."""
    d = np.subtract(ref.lab, test.lab, out=scratch("d", ref.lab.shape))
    dl, da, db = d
    np.abs(dl, out=dl)
    da *= da
    db *= db
    da += db
    colour = np.sqrt(da, out=da)  # HyAB
    colour += dl
    np.power(colour, _GQC, out=colour)
    low = np.multiply(colour, _LOW_SLOPE, out=dl)
    colour *= _HIGH_SLOPE
    colour += _HIGH_OFFSET
    np.minimum(colour, low, out=colour)
    edge = np.subtract(ref.edge, test.edge, out=scratch("edge diff", ref.edge.shape))
    np.abs(edge, out=edge)
    point = np.subtract(ref.point, test.point, out=db)
    np.abs(point, out=point)
    feature = np.maximum(edge, point, out=edge)
    feature *= _FEATURE_NORM
    np.sqrt(feature, out=feature)
    np.subtract(_f(1.0), feature, out=feature)
    return np.power(colour, feature, out=colour)


def _digest(image: np.ndarray) -> bytes:
    """A digest of a contiguous float32 image (its shape and its bytes): the memos' key."""
    digest = hashlib.blake2b(repr(image.shape).encode(), digest_size=16)
    digest.update(memoryview(image).cast("B"))
    return digest.digest()


def _as_rgb(image: object, what: str) -> np.ndarray:
    """``image`` as non-negative float32 (3, H, W); PhongkitError if not a finite HxWx3."""
    arr = np.asarray(image)
    if arr.dtype.kind not in "biuf" or arr.ndim != 3 or arr.shape[2] != 3 or arr.size == 0:
        raise PhongkitError(f"{what} must be a non-empty HxWx3 RGB image of real numbers, "
                            f"got shape {arr.shape} and dtype {arr.dtype}")
    if not np.isfinite(arr).all():
        raise PhongkitError(f"{what} has NaN or infinite values; HDR-FLIP needs finite pixels")
    return np.ascontiguousarray(np.maximum(arr, 0).astype(_F32).transpose(2, 0, 1))


class FlipReference:
    """A reference image preprocessed for HDR-FLIP at every exposure, to score many test
    images against cheaply.

    ``reference`` is an HxWx3 linear-RGB image (negative values are clipped to 0),
    ``exposure = (start, stop)`` the pinned exposure range in stops and ``ppd`` the
    pixels per degree (default flip-evaluator's, :data:`DEFAULT_PPD`). Construction tone
    maps, filters and feature-detects the reference at each exposure; :meth:`evaluate`
    does the same for a test image and combines the two.
    """

    #: exposures evaluated together (bounds the working set: E x H x W floats per array)
    chunk_pixels = 1 << 16
    #: recent scores kept, by the test image's digest: at most this many pixels of maps
    #: (64 MiB of float32) and this many scores (a comparison's ladder has about 16)
    memo_pixels = 1 << 24
    memo_scores = 32
    #: the largest reference :meth:`of` keeps for the next call (its arrays, in bytes)
    keep_bytes = 256 << 20
    _last: FlipReference | None = None
    _last_lock = threading.Lock()

    @classmethod
    def of(cls, reference: np.ndarray, exposure: tuple[float, float],
           ppd: float = DEFAULT_PPD) -> FlipReference:
        """A :class:`FlipReference` of ``reference``: the one made last in this process
        when it is of the same image (its content) at the same exposures and ppd, with
        the scores it remembers, else a new one (kept for the next call when its arrays
        take at most :attr:`keep_bytes`)."""
        image = _as_rgb(reference, "reference")
        try:
            key = (_digest(image), tuple(float(v) for v in exposure), float(_f(ppd)))
        except (TypeError, ValueError):
            return cls(reference, exposure, ppd)  # which says what is wrong with them
        with cls._last_lock:
            last = cls._last
            if last is not None and last._key == key:
                return last
        made = cls(reference, exposure, ppd)
        with cls._last_lock:
            cls._last = made if made.nbytes <= cls.keep_bytes else None
        return made

    def __init__(self, reference: np.ndarray, exposure: tuple[float, float],
                 ppd: float = DEFAULT_PPD) -> None:
        start, stop = exposure
        self.exposure = (float(start), float(stop))
        self.exposures = exposures(start, stop)
        self.ppd = float(ppd)
        ppd32 = _f(ppd)
        if not (math.isfinite(ppd32) and ppd32 > 0):
            raise PhongkitError(f"FLIP pixels per degree must be positive, got {ppd}")
        self._filters = _filters_at(float(ppd32))
        self._image = _as_rgb(reference, "reference")
        self.shape = (*self._image.shape[1:], 3)
        h, w = self.shape[:2]
        self._scales = np.array([_powf(2.0, e) for e in self.exposures], dtype=_F32)
        per = max(1, self.chunk_pixels // (h * w))
        self._chunks = [self._scales[i:i + per] for i in range(0, len(self._scales), per)]
        self._scratch = _ThreadScratch()
        self._sides = _map(lambda scales: _side(self._image, scales, self._filters,
                                                self._scratch.scratch, keep=True),
                           self._chunks)
        self._key = (_digest(self._image), self.exposure, float(ppd32))
        self._scores: OrderedDict[bytes, tuple[float, np.ndarray]] = OrderedDict()
        self._scores_lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        """What the preprocessed reference holds, in bytes."""
        return self._image.nbytes + sum(a.nbytes for side in self._sides
                                        for a in (side.lab, side.edge, side.point))

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        for transient in ("_scratch", "_scores", "_scores_lock"):
            del state[transient]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state, _scratch=_ThreadScratch(), _scores=OrderedDict(),
                             _scores_lock=threading.Lock())

    def _remember(self, key: bytes, mean: float, error: np.ndarray) -> None:
        """Keep a score, forgetting the oldest beyond :attr:`memo_pixels` and
        :attr:`memo_scores`."""
        with self._scores_lock:
            self._scores[key] = (mean, error)
            pixels = error.size * len(self._scores)
            while self._scores and (pixels > self.memo_pixels
                                    or len(self._scores) > self.memo_scores):
                self._scores.popitem(last=False)
                pixels -= error.size

    def holds(self, image: np.ndarray) -> bool:
        """Whether ``image`` (HxWx3) is this reference (compared as HDR-FLIP sees it:
        float32, negative values clipped)."""
        return np.array_equal(_as_rgb(image, "image"), self._image)

    def evaluate(self, test: np.ndarray) -> tuple[float, np.ndarray]:
        """``(mean, HxW float32 map)`` of HDR-FLIP of ``test`` (HxWx3) against the
        reference, as ``flip_evaluator.evaluate(reference, test, "HDR", ...)``."""
        image = _as_rgb(test, "test image")
        if image.shape != self._image.shape:
            raise ImageMismatchError(
                f"image size mismatch: test image is {image.shape[1]}x{image.shape[2]} but "
                f"reference is {self.shape[0]}x{self.shape[1]}; compare images of the same "
                "resolution")
        h, w = self.shape[:2]
        if np.array_equal(image, self._image):
            return 0.0, np.zeros((h, w), _F32)
        key = _digest(image)
        with self._scores_lock:
            known = self._scores.get(key)
            if known is not None:
                self._scores.move_to_end(key)
                return known[0], known[1].copy()

        def worst_of(chunk: tuple[np.ndarray, _Side]) -> np.ndarray:
            """The per-pixel maximum of LDR-FLIP over one chunk of exposures."""
            scales, ref = chunk
            scratch = self._scratch.scratch  # this thread's
            test_side = _side(image, scales, self._filters, scratch)
            return _error(ref, test_side, scratch).reshape(h, len(scales), w).max(axis=1)

        error = np.zeros((h, w), _F32)
        for worst in _map(worst_of, list(zip(self._chunks, self._sides))):
            np.maximum(error, worst, out=error)
        mean = float(np.cumsum(error.ravel(), dtype=_F32)[-1] / _f(h * w))
        self._remember(key, mean, error)
        return mean, error.copy()

    def evaluate_many(self, tests: Iterable[np.ndarray]) -> list[tuple[float, np.ndarray]]:
        """:meth:`evaluate` of each of ``tests``, one after the other (stacking tests is
        no faster: one exposure of one 256x256 image already fills the caches)."""
        return [self.evaluate(test) for test in tests]


def hdr_flip(reference: np.ndarray, test: np.ndarray, exposure: tuple[float, float],
             ppd: float = DEFAULT_PPD) -> tuple[float, np.ndarray]:
    """HDR-FLIP ``(mean, HxW map)`` of one test image against ``reference``."""
    return FlipReference(reference, exposure, ppd).evaluate(test)
