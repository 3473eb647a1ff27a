"""phongkit.flip against its oracle, flip-evaluator: HDR-FLIP maps and means on varied
images, exposure ranges and sizes, and the shared preprocessed reference."""

from __future__ import annotations

import pickle
import threading
from concurrent.futures import ThreadPoolExecutor

import flip_evaluator
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from phongkit import flip, ladder, metrics
from phongkit.errors import ImageMismatchError, PhongkitError
from phongkit.flip import FlipReference

#: agreement with flip-evaluator 1.7 (measured over these cases: mean <= 6e-6, map
#: <= 3e-5; both compute in float32 and differ in summation order, which the feature
#: term's square root amplifies where the images barely differ)
MEAN_TOL, MAP_TOL = 1e-5, 1e-4

EXPOSURE = metrics.DEFAULT_FLIP_EXPOSURE


def oracle(reference: np.ndarray, test: np.ndarray, exposure: tuple[float, float],
           **parameters: float) -> tuple[float, np.ndarray, dict]:
    """flip-evaluator's (mean, HxW map, parameters) in HDR mode, inputs clipped to >= 0."""
    ref32, test32 = (np.ascontiguousarray(np.maximum(a, 0.0), dtype=np.float32)
                     for a in (reference, test))
    error_map, mean, used = flip_evaluator.evaluate(
        ref32, test32, "HDR", applyMagma=False,
        parameters={"startExposure": exposure[0], "stopExposure": exposure[1], **parameters})
    return float(mean), error_map[..., 0], used


def assert_matches_oracle(reference, test, exposure=EXPOSURE, **kwargs) -> tuple[float, float]:
    mean, error_map = FlipReference(reference, exposure, **kwargs).evaluate(test)
    want_mean, want_map, _ = oracle(reference, test, exposure, **kwargs)
    assert error_map.dtype == np.float32 and error_map.shape == reference.shape[:2]
    mean_diff, map_diff = abs(mean - want_mean), float(np.abs(error_map - want_map).max())
    assert mean_diff <= MEAN_TOL and map_diff <= MAP_TOL, (mean_diff, map_diff)
    return mean_diff, map_diff


def hdr_noise(shape: tuple[int, int], seed: int, peak: float = 50.0) -> np.ndarray:
    """Noisy HDR radiance in [0, peak], most of it dark (a cube of uniform noise)."""
    return peak * np.random.default_rng(seed).random((*shape, 3)) ** 3


def rendered_looking(shape: tuple[int, int] = (48, 64)) -> np.ndarray:
    """A smooth, shaded, noisy image with a bright emitter and a black background."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    shade = 0.1 + 0.8 * np.clip(1.0 - np.hypot(x - 0.4, y - 0.6), 0, 1) ** 2
    img = shade[..., None] * np.array([0.8, 0.5, 0.3])
    img[(x > 0.3) & (x < 0.6) & (y < 0.15)] = 14.0  # the light, seen directly
    img[:, : w // 8] = 0.0  # background
    noise = np.random.default_rng(3).normal(1.0, 0.15, img.shape)
    return np.maximum(img * noise, 0.0)


def _black_regions() -> tuple[np.ndarray, np.ndarray]:
    ref = hdr_noise((32, 32), 4)
    ref[8:20, 4:28] = 0.0
    test = ref * 1.2
    test[:6] = 0.0
    return ref, test


def _bright_pixel(in_reference: bool) -> tuple[np.ndarray, np.ndarray]:
    ref = hdr_noise((32, 32), 5, peak=1.0)
    test = ref.copy()
    (ref if in_reference else test)[16, 16] = 1e4
    return ref, test


GRADIENT = np.broadcast_to(np.linspace(0, 3, 48)[None, :, None] * np.array([1, 0.8, 0.5]),
                           (40, 48, 3))
SCENE = rendered_looking()

CASES = {
    "noisy hdr": lambda: (hdr_noise((48, 64), 1), hdr_noise((48, 64), 2)),
    "noisy hdr, scaled": lambda: (hdr_noise((48, 64), 1), 1.3 * hdr_noise((48, 64), 1)),
    "smooth gradient": lambda: (GRADIENT, GRADIENT[:, ::-1] * 1.1),
    "constant": lambda: (np.full((20, 30, 3), 0.4), np.full((20, 30, 3), 0.5)),
    "constant vs black": lambda: (np.full((20, 30, 3), 0.4), np.zeros((20, 30, 3))),
    "black regions": _black_regions,
    "bright test pixel": lambda: _bright_pixel(in_reference=False),
    "bright reference pixel": lambda: _bright_pixel(in_reference=True),
    "negatives clipped": lambda: (hdr_noise((24, 24), 6) - 5, hdr_noise((24, 24), 7) - 3),
    "non-square 37x53": lambda: (hdr_noise((37, 53), 8), hdr_noise((37, 53), 8) * 0.7),
    "8x8": lambda: (hdr_noise((8, 8), 9), hdr_noise((8, 8), 10)),
    "3x5 (below the filter radius)": lambda: (hdr_noise((3, 5), 11), hdr_noise((3, 5), 12)),
    "1x1": lambda: (hdr_noise((1, 1), 13), hdr_noise((1, 1), 14)),
    "1x40": lambda: (hdr_noise((1, 40), 15), hdr_noise((1, 40), 16)),
    # more rows (H x exposures) and columns (W x exposures) than one matrix product takes
    "80x30": lambda: (hdr_noise((80, 30), 17), hdr_noise((80, 30), 17) * 1.1),
    "10x600": lambda: (hdr_noise((10, 600), 18), hdr_noise((10, 600), 19)),
    "rendered, blurred copy": lambda: (SCENE, gaussian_filter(SCENE, (1.5, 1.5, 0))),
    "rendered, scaled copy": lambda: (SCENE, SCENE * 0.8),
}


@pytest.mark.parametrize("case", CASES)
def test_matches_flip_evaluator(case):
    reference, test = CASES[case]()
    assert_matches_oracle(reference, test)


@pytest.mark.parametrize("exposure", [(1.0, 1.0), (-2.5, -2.5), (-2.3, 3.1), (0.1, 1.2),
                                      (0.0, 1.0), (-10.0, 10.0), (2.0, 2.5)])
def test_matches_flip_evaluator_at_other_exposures(exposure):
    reference = hdr_noise((40, 40), 20)
    assert_matches_oracle(reference, reference * 1.3, exposure)
    assert_matches_oracle(SCENE, gaussian_filter(SCENE, (1, 1, 0)), exposure)


@pytest.mark.parametrize("ppd", [30.0, 67.0, 100.0])
def test_matches_flip_evaluator_at_other_pixels_per_degree(ppd):
    assert_matches_oracle(SCENE, gaussian_filter(SCENE, (1, 1, 0)), ppd=ppd)


@pytest.mark.parametrize("exposure", [(-3.0, 4.0), (1.0, 1.0), (-2.3, 3.1), (0.1, 1.2),
                                      (-0.5, 0.5), (-10.0, 10.0)])
def test_exposures_and_ppd_are_flip_evaluators(exposure):
    _, _, used = oracle(np.ones((4, 4, 3)), np.ones((4, 4, 3)), exposure)
    stops = flip.exposures(*exposure)
    assert len(stops) == used["numExposures"] and stops[0] == used["startExposure"]
    # the last is start + (n - 1) step in float32, as FLIP's loop has it: not always stop
    assert stops[-1] == pytest.approx(used["stopExposure"], abs=1e-6)
    assert flip.DEFAULT_PPD == used["ppd"]


# ------------------------------------------------------------- identities and sharing


@pytest.mark.parametrize("image", [hdr_noise((30, 20), 21), np.zeros((5, 5, 3)), SCENE])
def test_identical_images_score_exactly_zero(image):
    mean, error_map = FlipReference(image, EXPOSURE).evaluate(image.copy())
    assert mean == 0.0 and not error_map.any()
    # identical as FLIP sees them: float32, negative values clipped to 0
    shifted = image.astype(np.float32).astype(np.float64)
    shifted[0, 0] = -1.0
    negative = shifted.copy()
    negative[0, 0] = -7.0
    assert FlipReference(shifted, EXPOSURE).evaluate(negative)[0] == 0.0


def test_one_reference_scores_each_test_as_flip_evaluator():
    """Two different tests against one FlipReference: each gets its own value (what the
    reference shares is its half only), in either order and repeated."""
    reference = SCENE
    tests = [gaussian_filter(SCENE, (1.5, 1.5, 0)), SCENE * 0.8, hdr_noise(SCENE.shape[:2], 22)]
    shared = FlipReference(reference, EXPOSURE)
    first = [shared.evaluate(t) for t in tests]
    again = [shared.evaluate(t) for t in reversed(tests)][::-1]
    for test, (mean, error_map), (mean2, map2) in zip(tests, first, again):
        want_mean, want_map, _ = oracle(reference, test, EXPOSURE)
        assert abs(mean - want_mean) <= MEAN_TOL
        assert np.abs(error_map - want_map).max() <= MAP_TOL
        assert mean2 == mean and np.array_equal(map2, error_map)
    assert len({round(m, 6) for m, _ in first}) == 3


def test_batched_and_single_evaluations_agree():
    shared = FlipReference(SCENE, EXPOSURE)
    tests = [SCENE * s for s in (0.5, 0.9, 1.1)]
    for (m1, map1), (m2, map2) in zip(shared.evaluate_many(tests),
                                      [shared.evaluate(t) for t in tests]):
        assert m1 == m2 and np.array_equal(map1, map2)
    assert flip.hdr_flip(SCENE, tests[0], EXPOSURE)[0] == shared.evaluate(tests[0])[0]


def test_a_reference_pickles_and_serves_threads(monkeypatch):
    monkeypatch.setattr(FlipReference, "memo_scores", 0)  # every evaluation computes
    shared = FlipReference(SCENE, EXPOSURE)
    tests = [SCENE * s for s in (0.5, 0.7, 0.9, 1.1)]
    want = [shared.evaluate(t) for t in tests]
    copy = pickle.loads(pickle.dumps(shared))
    assert all(copy.evaluate(t)[0] == m for t, (m, _) in zip(tests, want))
    with ThreadPoolExecutor(2) as pool:  # each thread in scratch arrays of its own
        got = list(pool.map(shared.evaluate, tests * 3))
    for (m, error_map), (m2, map2) in zip(want * 3, got):
        assert m == m2 and np.array_equal(error_map, map2)


@pytest.fixture
def flip_threads():
    """flip.set_threads for one test; the default again after it."""
    yield flip.set_threads
    flip.set_threads(flip.available_cores())


@pytest.mark.parametrize("per_chunk", [1, 3])
def test_exposures_on_several_threads_are_the_numbers_of_one(monkeypatch, flip_threads,
                                                             per_chunk):
    """A test's exposures run on the pool's threads at once (each in arrays of its own);
    the per-pixel maximum over them is exact in any order: bit for bit one thread's."""
    reference = hdr_noise((32, 48), 31)
    tests = [hdr_noise((32, 48), seed) for seed in (32, 33)]
    monkeypatch.setattr(FlipReference, "chunk_pixels", per_chunk * 32 * 48)
    monkeypatch.setattr(FlipReference, "memo_scores", 0)  # one's tests computed again
    flip_threads(1)
    one = FlipReference(reference, EXPOSURE)
    want = [one.evaluate(t) for t in tests]
    threads = set()
    side = flip._side
    monkeypatch.setattr(flip, "_side", lambda *a, **k: threads.add(
        threading.current_thread().name) or side(*a, **k))
    flip_threads(3)
    several = FlipReference(reference, EXPOSURE)
    got = [several.evaluate(t) for t in tests] + [one.evaluate(t) for t in tests]
    for (mean, error_map), (mean2, map2) in zip(want * 2, got):
        assert mean == mean2 and np.array_equal(error_map, map2)
    pool_threads = {name for name in threads if name.startswith("phongkit-flip")}
    assert len(pool_threads) > 1 and threading.current_thread().name not in threads


def _score_in_child(image: np.ndarray) -> float:
    return FlipReference(image, EXPOSURE).evaluate(image * 0.5)[0]


def test_a_forked_process_evaluates_on_a_pool_of_its_own(monkeypatch, flip_threads):
    """A child forked after the pool started has none of its threads: it starts its own
    (without that it hung, waiting for threads that were not there)."""
    import multiprocessing

    monkeypatch.setattr(FlipReference, "chunk_pixels", SCENE.shape[0] * SCENE.shape[1])
    flip_threads(2)
    want = FlipReference(SCENE, EXPOSURE).evaluate(SCENE * 0.5)[0]  # the pool is running
    assert flip._pool is not None
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(_score_in_child, (SCENE,)).get(timeout=60) == want


@pytest.mark.parametrize("per_chunk", [1, 3])
def test_exposures_in_chunks_agree_with_all_at_once(monkeypatch, per_chunk):
    """Large images are processed a few exposures at a time (256x256: one); the matrix
    products then have other shapes, which changes only rounding."""
    reference, test = hdr_noise((24, 40), 23), hdr_noise((24, 40), 24)
    whole = FlipReference(reference, EXPOSURE).evaluate(test)
    monkeypatch.setattr(FlipReference, "chunk_pixels", per_chunk * 24 * 40)
    chunked = FlipReference(reference, EXPOSURE)
    assert len(chunked._chunks) == -(-7 // per_chunk)
    mean, error_map = chunked.evaluate(test)
    assert mean == pytest.approx(whole[0], abs=1e-6)
    assert np.abs(error_map - whole[1]).max() <= 1e-5


def _counting_sides(monkeypatch) -> list[int]:
    """flip._side's calls from now on (one per image and chunk of exposures)."""
    calls: list[int] = []
    side = flip._side
    monkeypatch.setattr(flip, "_side", lambda *a, **k: calls.append(1) or side(*a, **k))
    return calls


def test_a_score_is_remembered_by_the_images_content(monkeypatch):
    """HDR-FLIP is a function of its two images: a test image the reference has scored
    (its content, not the same array) is scored from memory, the same numbers bit for
    bit, in a map of the caller's own; another image is computed."""
    shared = FlipReference(SCENE, EXPOSURE)
    test = SCENE * 0.7
    calls = _counting_sides(monkeypatch)
    mean, error_map = shared.evaluate(test)
    computed = len(calls)
    assert computed > 0
    kept = error_map.copy()
    error_map[:] = 7.0  # the caller's array: the memory is not touched
    again_mean, again_map = shared.evaluate(test.copy())
    assert len(calls) == computed
    assert again_mean == mean and np.array_equal(again_map, kept)
    monkeypatch.setattr(FlipReference, "memo_scores", 0)
    fresh = FlipReference(SCENE, EXPOSURE).evaluate(test)  # computed again
    assert fresh[0] == mean and np.array_equal(fresh[1], kept)
    before = len(calls)
    other = shared.evaluate(test * 1.01)
    assert len(calls) > before and other[0] != mean


def test_the_remembered_scores_are_bounded(monkeypatch):
    monkeypatch.setattr(FlipReference, "memo_scores", 2)
    shared = FlipReference(SCENE, EXPOSURE)
    for scale in (0.5, 0.6, 0.7):
        shared.evaluate(SCENE * scale)
    assert len(shared._scores) == 2
    monkeypatch.setattr(FlipReference, "memo_pixels", SCENE.shape[0] * SCENE.shape[1])
    shared.evaluate(SCENE * 0.8)
    assert len(shared._scores) == 1
    calls = _counting_sides(monkeypatch)
    shared.evaluate(SCENE * 0.5)  # forgotten: computed again
    assert calls


def test_of_hands_out_the_last_reference_of_the_same_image(monkeypatch):
    """What a sweep's points share: the reference preprocessed once per process, found by
    its content, exposures and ppd; another image or setting makes a new one."""
    made = FlipReference.of(SCENE, EXPOSURE)
    assert FlipReference.of(SCENE.copy(), EXPOSURE) is made
    assert FlipReference.of(SCENE * 0.5, EXPOSURE) is not made
    assert FlipReference.of(SCENE, (-2.0, 4.0)).exposure == (-2.0, 4.0)
    assert FlipReference.of(SCENE, EXPOSURE, ppd=30.0).ppd == 30.0
    again = FlipReference.of(SCENE, EXPOSURE)
    assert again is not made and FlipReference.of(SCENE, EXPOSURE) is again
    monkeypatch.setattr(FlipReference, "keep_bytes", again.nbytes - 1)  # too large to keep
    first = FlipReference.of(SCENE * 0.9, EXPOSURE)
    assert FlipReference.of(SCENE * 0.9, EXPOSURE) is not first


def test_bad_inputs_are_phongkit_errors():
    ref = FlipReference(np.ones((4, 6, 3)), EXPOSURE)
    with pytest.raises(ImageMismatchError, match="size mismatch"):
        ref.evaluate(np.ones((6, 4, 3)))
    for bad in (np.ones((4, 6)), np.ones((4, 6, 4)), np.full((4, 6, 3), np.nan)):
        with pytest.raises(PhongkitError):
            ref.evaluate(bad)
    with pytest.raises(PhongkitError, match="exposure"):
        FlipReference(np.ones((4, 6, 3)), (2.0, 1.0))
    with pytest.raises(PhongkitError, match="pixels per degree"):
        FlipReference(np.ones((4, 6, 3)), EXPOSURE, ppd=0.0)
    with pytest.raises(PhongkitError, match="exposure"):
        FlipReference.of(np.ones((4, 6, 3)), (float("nan"), 1.0))
    with pytest.raises(PhongkitError, match="pixels per degree"):
        FlipReference.of(np.ones((4, 6, 3)), EXPOSURE, ppd=-1.0)


# ------------------------------------------------------------- metrics and the ladder


def test_image_pair_scores_against_its_cached_reference():
    test = SCENE * 0.8
    pair = metrics.ImagePair(test, SCENE)
    assert pair.flip_reference is pair.flip_reference
    assert pair.flip_reference.holds(SCENE)
    mean, error_map = pair.flip
    assert (mean, error_map.tolist()) == (metrics.flip(test, SCENE)[0],
                                          metrics.flip(test, SCENE)[1].tolist())
    assert mean == pytest.approx(oracle(SCENE, test, EXPOSURE)[0], abs=MEAN_TOL)


def test_flip_refuses_a_reference_of_another_image_or_exposure():
    reference = FlipReference(SCENE, EXPOSURE)
    assert metrics.flip(SCENE * 0.5, SCENE, reference=reference)[0] > 0
    with pytest.raises(PhongkitError, match="FLIP reference"):
        metrics.flip(SCENE, SCENE * 0.5, reference=reference)
    with pytest.raises(PhongkitError, match="FLIP reference"):
        metrics.flip(SCENE * 0.5, SCENE, exposure=(0.0, 1.0), reference=reference)


def test_ladder_scores_every_rung_against_one_reference(monkeypatch):
    global_ = SCENE
    images = [SCENE * 0.5, SCENE * 0.5, gaussian_filter(SCENE, (1, 1, 0)), global_]
    made = []
    real_init = FlipReference.__init__

    def counted(self, *args, **kwargs):
        made.append(1)
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(FlipReference, "__init__", counted)
    monkeypatch.setattr(FlipReference, "_last", None)  # none kept from an earlier test

    def rungs() -> list[ladder.Rung]:
        return [ladder.Rung(i, i, img) for i, img in zip(("a", "b", "c", "global"), images)]

    alone = ladder.measure(rungs(), global_)
    assert len(made) == 1  # made once for all rungs, and only because none was given
    shared = ladder.measure(rungs(), global_, flip_reference=FlipReference(global_, EXPOSURE),
                            known_flip={"c": 0.25})
    assert len(made) == 2
    for a, b in zip(alone, shared):
        assert b.flip == (0.25 if b.id == "c" else a.flip)
    assert alone[0].flip == alone[1].flip > 0 and alone[-1].flip == 0.0
    assert alone[0].flip == pytest.approx(oracle(global_, images[0], EXPOSURE)[0], abs=MEAN_TOL)
