"""phongkit.exr: round trips, file errors, atomic writes."""

from __future__ import annotations

import os
import pathlib

import numpy as np
import OpenEXR
import pytest

from phongkit import exr
from phongkit.errors import ExrFileError, ImageMismatchError, PhongkitError


@pytest.fixture
def rgb() -> np.ndarray:
    return np.random.default_rng(1).random((3, 5, 3), dtype=np.float32) * 4.0


def _leftovers(directory: pathlib.Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# ---------------------------------------------------------------------- round trip


def test_round_trip_is_bit_exact_with_aovs_and_attributes(tmp_path, rgb):
    diffuse = rgb * 0.25
    depth = rgb[:, :, 0] + 1.0
    attributes = {"technique": "local", "spp": 64, "seed": -3, "scale": 0.1, "note": ""}
    path = exr.write_exr(
        tmp_path / "img.exr",
        rgb,
        aovs={"diffuse": diffuse, "depth": depth},
        attributes=attributes,
    )
    assert path == tmp_path / "img.exr"

    image = exr.read_exr(path)
    assert image.rgb.dtype == np.float32 and image.rgb.shape == (3, 5, 3)
    np.testing.assert_array_equal(image.rgb, rgb)
    assert sorted(image.aovs) == ["depth", "diffuse"]
    np.testing.assert_array_equal(image.aovs["diffuse"], diffuse)
    np.testing.assert_array_equal(image.aovs["depth"], depth)
    assert image.aovs["depth"].shape == (3, 5)
    for key, value in attributes.items():
        assert image.attributes[key] == value and type(image.attributes[key]) is type(value)
    assert image.attributes["version"]  # always recorded
    assert image.path == path and image.shape == (3, 5)


def test_file_layout_is_float32_zip_with_layered_channels(tmp_path, rgb):
    path = exr.write_exr(tmp_path / "img.exr", rgb, aovs={"specular": rgb, "mask": rgb[..., 0]})
    f = OpenEXR.File(str(path), header_only=True)
    header = f.header()
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    names = sorted(ch.name for ch in header["channels"])
    assert names == ["B", "G", "R", "mask.Y", "specular.B", "specular.G", "specular.R"]
    assert header["phongkit:version"]
    stored = OpenEXR.File(str(path), separate_channels=True).channels()
    assert {ch.pixels.dtype for ch in stored.values()} == {np.dtype(np.float32)}


def test_float64_and_non_contiguous_inputs_are_written_correctly(tmp_path):
    base = np.arange(4 * 6 * 3, dtype=np.float64).reshape(4, 6, 3) / 7.0
    transposed = base.transpose(1, 0, 2)[::-1]  # 6x4x3, negative strides, not C-contiguous
    assert not transposed.flags["C_CONTIGUOUS"]
    strided_aov = base[:, :, 1].T  # 6x4 Fortran-ordered view
    path = exr.write_exr(tmp_path / "nc.exr", transposed, aovs={"g": strided_aov})
    image = exr.read_exr(path)
    np.testing.assert_array_equal(image.rgb, transposed.astype(np.float32))
    np.testing.assert_array_equal(image.aovs["g"], strided_aov.astype(np.float32))


def test_gray_y_only_file_is_read_as_rgb(tmp_path):
    gray = np.linspace(0, 1, 6, dtype=np.float32).reshape(2, 3)
    path = tmp_path / "gray.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"Y": gray}).write(str(path))
    image = exr.read_exr(path)
    assert image.rgb.shape == (2, 3, 3)
    for c in range(3):
        np.testing.assert_array_equal(image.rgb[:, :, c], gray)


def test_creates_parent_directories_and_overwrites(tmp_path, rgb):
    path = tmp_path / "a" / "b" / "img.exr"
    exr.write_exr(path, rgb)
    exr.write_exr(path, rgb * 2)
    np.testing.assert_array_equal(exr.read_exr(path).rgb, rgb * 2)
    assert _leftovers(path.parent) == ["img.exr"]


def test_opens_in_openimageio(tmp_path, rgb):
    oiio = pytest.importorskip("OpenImageIO")
    path = exr.write_exr(tmp_path / "img.exr", rgb, aovs={"diffuse": rgb}, attributes={"spp": 8})
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        spec = inp.spec()
        assert (spec.width, spec.height) == (5, 3)
        assert list(spec.channelnames) == ["R", "G", "B", "diffuse.R", "diffuse.G", "diffuse.B"]
        assert spec.getattribute("phongkit:spp") == 8
        pixels = inp.read_image(format="float")
    finally:
        inp.close()
    np.testing.assert_array_equal(pixels[:, :, :3], rgb)


def test_a_rendered_reference_opens_in_openimageio(tmp_path):
    """A real render (light_paths: RGB, its channels, second moments and variance) reads
    back in OpenImageIO with every layer phongkit wrote, bit for bit."""
    oiio = pytest.importorskip("OpenImageIO")
    import phongkit as pk

    image = pk.render(pk.load_scene("cornell_box", res=16), "global", spp=4)
    path = image.save(tmp_path / "global.exr")
    ours = exr.read_exr(path)
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        spec = inp.spec()
        names = list(spec.channelnames)
        pixels = inp.read_image(format="float")
    finally:
        inp.close()
    assert (spec.width, spec.height) == (16, 16)
    assert names[:3] == ["R", "G", "B"] and len(names) == 3 + 3 * len(ours.aovs)
    np.testing.assert_array_equal(pixels[:, :, :3], ours.rgb)
    for layer, values in ours.aovs.items():
        at = names.index(f"{layer}.R")
        np.testing.assert_array_equal(pixels[:, :, at:at + 3], values, err_msg=layer)
    assert {"variance", "bounce.1", "m2.image"} <= set(ours.aovs)


# ---------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize(
    "bad", [np.zeros((4, 4)), np.zeros((4, 4, 4)), np.zeros((0, 4, 3)), np.array(["a"])]
)
def test_write_rejects_bad_rgb(tmp_path, bad):
    with pytest.raises(PhongkitError):
        exr.write_exr(tmp_path / "x.exr", bad)
    assert _leftovers(tmp_path) == []


def test_write_rejects_aov_of_other_size(tmp_path, rgb):
    with pytest.raises(ImageMismatchError, match="AOV 'diffuse'"):
        exr.write_exr(tmp_path / "x.exr", rgb, aovs={"diffuse": np.zeros((2, 2, 3))})


@pytest.mark.parametrize("value", [True, 2**40, [1, 2], None])
def test_write_rejects_unsupported_attributes(tmp_path, rgb, value):
    with pytest.raises(PhongkitError, match="attribute"):
        exr.write_exr(tmp_path / "x.exr", rgb, attributes={"key": value})


def test_unwritable_destination_names_the_path(tmp_path, rgb):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a regular file")
    target = blocker / "img.exr"
    with pytest.raises(PhongkitError) as info:
        exr.write_exr(target, rgb)
    message = str(info.value)
    assert str(target) in message and "\n" not in message and "writable" in message
    with pytest.raises(PhongkitError, match="directory"):
        exr.write_exr(tmp_path, rgb)  # the destination is a directory


# ------------------------------------------------------------------ atomic writes


def test_interrupted_write_leaves_no_file(tmp_path, rgb, monkeypatch):
    real_write = exr._write_exr_file

    def write_half_then_interrupt(header, channels, path):
        real_write(header, channels, path)
        size = os.path.getsize(path)
        with open(path, "r+b") as fh:
            fh.truncate(size // 2)
        raise KeyboardInterrupt

    monkeypatch.setattr(exr, "_write_exr_file", write_half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        exr.write_exr(tmp_path / "img.exr", rgb)
    assert _leftovers(tmp_path) == []


def test_failed_overwrite_keeps_the_old_file(tmp_path, rgb, monkeypatch):
    path = exr.write_exr(tmp_path / "img.exr", rgb)
    before = exr.file_sha256(path)

    def fail(header, channels, path):
        raise RuntimeError("disk full")

    monkeypatch.setattr(exr, "_write_exr_file", fail)
    with pytest.raises(PhongkitError, match="disk full"):
        exr.write_exr(path, rgb * 2)
    assert exr.file_sha256(path) == before
    assert _leftovers(tmp_path) == ["img.exr"]


# ------------------------------------------------------------------- read errors


def _assert_one_line_naming(info: pytest.ExceptionInfo, path: pathlib.Path) -> None:
    message = str(info.value)
    assert str(path) in message and "\n" not in message


def test_missing_file(tmp_path):
    path = tmp_path / "nope.exr"
    with pytest.raises(ExrFileError, match="no such file") as info:
        exr.read_exr(path)
    _assert_one_line_naming(info, path)


def test_text_file_named_exr(tmp_path):
    path = tmp_path / "text.exr"
    path.write_text("this is not an image\n")
    with pytest.raises(ExrFileError, match="not an OpenEXR file") as info:
        exr.read_exr(path)
    _assert_one_line_naming(info, path)


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.02])
def test_truncated_file(tmp_path, rgb, keep):
    path = exr.write_exr(tmp_path / "img.exr", rgb)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(ExrFileError) as info:
        exr.read_exr(path)
    _assert_one_line_naming(info, path)


def test_missing_rgb_channels(tmp_path):
    path = tmp_path / "depth.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"Z": np.zeros((2, 2), np.float32)}).write(str(path))
    with pytest.raises(ExrFileError, match=r"no R, G, B .*found: Z") as info:
        exr.read_exr(path)
    _assert_one_line_naming(info, path)


def test_directory_is_not_an_exr(tmp_path):
    with pytest.raises(ExrFileError, match="not a regular file"):
        exr.read_exr(tmp_path)


# ------------------------------------------------------------------------ helpers


def test_check_same_shape():
    exr.check_same_shape(np.zeros((2, 3, 3)), np.ones((2, 3, 3)))
    with pytest.raises(ImageMismatchError) as info:
        exr.check_same_shape(np.zeros((2, 3, 3)), np.zeros((4, 3, 3)), names=("test", "ref"))
    message = str(info.value)
    assert "test is 3x2" in message and "ref is 3x4" in message and "\n" not in message


def test_file_sha256(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"abc")
    expected = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    assert exr.file_sha256(path) == expected
    with pytest.raises(PhongkitError, match="nope"):
        exr.file_sha256(tmp_path / "nope")
