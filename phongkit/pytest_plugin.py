"""pytest plugin: compare images with checksummed EXR references (``phongkit_reference``).

Installed with phongkit (entry point ``pytest11``: ``phongkit = "phongkit.pytest_plugin"``),
so any project's tests can use the fixture without a conftest::

    def test_shading(phongkit_reference):
        image = pk.render(pk.load_scene("cornell_box", res=16, spp=4), "local", seed=0)
        phongkit_reference("cornell_box_local", image)

    def test_path_traced(phongkit_reference):
        scene = pk.load_scene("cornell_box", res=16)
        if phongkit_reference.updating:            # a low-noise reference + its variance
            ref = pk.render(scene, "global", spp=8192, seed=0)   # ref.variance: moments
            phongkit_reference("cornell_box_global", ref.rgb, variance=ref.variance)
        else:                                      # an independent render, other seeds
            phongkit_reference("cornell_box_global",
                               pk.render(scene, "global", spp=1024, seed=1_000_003))

``phongkit_reference(name, image, *, variance=None, **tolerances)`` compares ``image``
(array, ``pk.Image`` or EXR path) with ``<references>/<name>.exr``:

- **with a** ``variance`` **layer** in the reference (a Monte Carlo reference): the
  z-test :func:`phongkit.testing.assert_unbiased` (keywords ``spp``,
  ``actual_variance``, ``alpha``, ``pass_fraction``, ``min_var``; the reference's spp is
  read from its header). Valid in any Mitsuba variant.
- **without one** (a deterministic render): :func:`phongkit.testing.assert_images_close`
  with :data:`DEFAULT_TOLERANCES` (``metric="abs"``, ``fail=1e-4``, ``failpercent=1``:
  a re-render with the same scene, spp and seed is bit-identical; the 1 % of pixels lets
  another CPU's rounding flip an edge sample) unless the call overrides fields of it
  (the keywords of :class:`phongkit.testing.Tolerances`). The reference holds R, G, B
  only, so the image's AOV layers are not compared. Such a
  reference is compared only in the variant that made it (its ``phongkit:variant``
  header attribute); in another variant the test is skipped (see the variants section
  of :mod:`phongkit.testing`).

Options:

``--phongkit-update-refs``
    (Re)write the references instead of comparing: ``<name>.exr`` (RGB, plus the
    ``variance`` layer when ``variance=`` is given; provenance such as technique, spp,
    seed and variant from a ``pk.Image``) and ``<name>.sha256`` beside it
    (``sha256sum -c`` format). ``phongkit_reference.updating`` tells a test which mode
    it runs in, so it can render a better reference than the image it checks.
``--phongkit-references DIR`` / ini option ``phongkit_references``
    Where references live. Default: ``tests/references`` under pytest's rootdir (ini
    paths are relative to the ini file's folder).

``phongkit_shader(scene, "my_phong.frag", **options)`` grades a GLSL fragment shader
against ``local_phong`` (:func:`phongkit.raster.user_shader.check_shader`; ``scene`` is a
loaded scene or a name, with ``res=`` then): it fails the test with the verdict, its
hints and the error maps written to the test's temporary folder; it skips the test with
one line where no OpenGL (EGL) context can be made::

    def test_my_shader(phongkit_shader):
        phongkit_shader("cornell_box", "my_phong.frag", res=64)

A reference whose bytes do not match its ``.sha256`` (or that has none, or that is not
a readable EXR) fails the test with a message that names the file and the command that
regenerates it; a missing reference likewise. On a failed comparison the actual,
reference and difference EXRs are written to the test's temporary folder
(``tmp_path``-style, kept by pytest for the last three runs), listed in the failure
message and again in a "phongkit image differences" section of the terminal summary.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

__all__ = ["DEFAULT_TOLERANCES", "ReferenceChecker", "phongkit_reference", "phongkit_shader"]

#: What a reference without variance is compared with, unless a call says otherwise
#: (the keywords of phongkit.testing.Tolerances; a dict, so that importing the plugin
#: loads nothing of phongkit).
DEFAULT_TOLERANCES = {"metric": "abs", "fail": 1e-4, "failpercent": 1.0}

_UPDATE_OPTION = "--phongkit-update-refs"
_NAME = re.compile(r"^[A-Za-z0-9_.+-]+(/[A-Za-z0-9_.+-]+)*$")
_Z_TEST_KEYS = {"spp", "actual_variance", "alpha", "pass_fraction", "min_var"}
#: the fields of phongkit.testing.Tolerances (a test holds the two together)
_CLOSE_KEYS = {"metric", "fail", "failpercent", "hardfail", "warn", "warnpercent", "hardwarn"}

_DIFFS = pytest.StashKey[list]()
_WRITTEN = pytest.StashKey[list]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("phongkit", "phongkit image references")
    group.addoption(_UPDATE_OPTION, action="store_true", default=False,
                    help="(re)write the EXR references that phongkit_reference compares "
                         "with, instead of comparing")
    group.addoption("--phongkit-references", default=None, metavar="DIR",
                    help="folder of the EXR references (default: the ini option "
                         "phongkit_references, else <rootdir>/tests/references)")
    parser.addini("phongkit_references", default="",
                  help="folder of phongkit's EXR references, relative to the ini file "
                       "(default: tests/references under the rootdir)")


def pytest_configure(config: pytest.Config) -> None:
    config.stash[_DIFFS] = []
    config.stash[_WRITTEN] = []


def references_dir(config: pytest.Config) -> Path:
    """The folder the references of this session live in (see the module docstring)."""
    option = config.getoption("--phongkit-references")
    if option:
        return Path(option).resolve()
    ini = config.getini("phongkit_references")
    if ini:
        base = config.inipath.parent if config.inipath else config.rootpath
        return (base / ini).resolve()
    return config.rootpath / "tests" / "references"


class ReferenceChecker:
    """The ``phongkit_reference`` fixture's value: call it with (name, image)."""

    def __init__(self, request: pytest.FixtureRequest,
                 tmp_path_factory: pytest.TempPathFactory) -> None:
        self._request = request
        self._tmp_factory = tmp_path_factory
        self.config = request.config
        #: True under ``--phongkit-update-refs``: calls write references, compare nothing.
        self.updating: bool = bool(self.config.getoption(_UPDATE_OPTION))
        #: where the references are read from and written to.
        self.directory: Path = references_dir(self.config)

    # ------------------------------------------------------------------ paths, commands

    def path(self, name: str) -> Path:
        """``<directory>/<name>.exr``."""
        if not isinstance(name, str) or not _NAME.match(name) or ".." in name.split("/"):
            raise ValueError(f"reference names are letters, digits and _.+- (with / for "
                             f"subfolders), got {name!r}")
        return self.directory / f"{name}.exr"

    def update_command(self) -> str:
        """The command that rewrites this test's references, run from the rootdir."""
        node = shlex.quote(self._request.node.nodeid)
        return f"python -m pytest {node} {_UPDATE_OPTION}"

    def _regenerate_hint(self) -> str:
        return f"regenerate it with: {self.update_command()} (from {self.config.rootpath})"

    # ----------------------------------------------------------------------- the call

    def __call__(self, name: str, actual: object, *, variance: object = None,
                 **tolerances: object) -> object:
        """Compare ``actual`` with reference ``name``, or write it when updating.

        ``variance`` (HxWx3 or HxW variance of the pixel means) is stored with the
        reference when updating and ignored otherwise. ``tolerances`` override
        :data:`DEFAULT_TOLERANCES` (deterministic references) or the z-test's
        arguments (references with a variance). Returns the comparison result.
        """
        __tracebackhide__ = True
        unknown = set(tolerances) - _Z_TEST_KEYS - _CLOSE_KEYS
        if unknown:
            raise TypeError(f"phongkit_reference got unknown keywords {sorted(unknown)}; "
                            f"tolerances are {sorted(_CLOSE_KEYS)}, z-test arguments "
                            f"{sorted(_Z_TEST_KEYS)}")
        path = self.path(name)
        if self.updating:
            return self._write(path, actual, variance)
        return self._compare(name, path, actual, tolerances)

    def _write(self, path: Path, actual: object, variance: object) -> Path:
        import numpy as np

        from phongkit.exr import write_exr
        from phongkit.files import write_checksum
        from phongkit.testing import load_image

        rgb, meta, _ = load_image(actual, "image")
        attributes: dict[str, object] = {
            key: value for key, value in meta.items()
            if key in ("technique", "spp", "seed", "variant", "scene", "scene_hash")
            and isinstance(value, (str, int, float)) and not isinstance(value, bool)
        }
        if "variant" not in attributes:
            variant = _current_variant()
            if variant:
                attributes["variant"] = variant
        attributes["update_command"] = self.update_command()
        aovs = {}
        if variance is not None:
            var = np.asarray(variance, dtype=np.float32)
            if var.shape not in (rgb.shape, rgb.shape[:2]):
                raise ValueError(f"variance must have the image's shape {rgb.shape} (or "
                                 f"{rgb.shape[:2]}), got {var.shape}")
            aovs["variance"] = var
        written = write_exr(path, rgb.astype(np.float32), aovs=aovs, attributes=attributes)
        write_checksum(written)
        self.config.stash[_WRITTEN].append(written)
        return written

    def _load_reference(self, name: str, path: Path):  # noqa: ANN202 - an ExrImage
        __tracebackhide__ = True
        from phongkit.errors import ExrFileError
        from phongkit.exr import read_exr
        from phongkit.files import checksum_path, file_sha256, read_checksum

        if not path.exists():
            pytest.fail(f"phongkit reference {name!r} does not exist: no {path}; create it "
                        f"with: {self.update_command()} (from {self.config.rootpath})",
                        pytrace=False)
        checksum = checksum_path(path)
        if not checksum.is_file():
            pytest.fail(f"phongkit reference {path} has no checksum file {checksum.name}, so "
                        f"it cannot be trusted; {self._regenerate_hint()}", pytrace=False)
        expected = read_checksum(path)
        actual_sum = file_sha256(path)
        if expected != actual_sum:
            says = f"says {expected[:16]}..." if expected else f"is not a checksum of {path.name}"
            pytest.fail(f"phongkit reference {path} is corrupt: its SHA-256 is "
                        f"{actual_sum[:16]}... but {checksum.name} {says}; "
                        f"{self._regenerate_hint()}, or restore both files from version "
                        "control", pytrace=False)
        try:
            return read_exr(path)
        except ExrFileError as exc:
            pytest.fail(f"phongkit reference {path} cannot be read ({exc}); "
                        f"{self._regenerate_hint()}", pytrace=False)

    def _compare(self, name: str, path: Path, actual: object,
                 tolerances: dict[str, object]) -> object:
        __tracebackhide__ = True
        from phongkit.testing import (
            ImagesDifferError,
            Tolerances,
            assert_images_close,
            assert_unbiased,
        )

        reference = self._load_reference(name, path)
        out = self._tmp_factory.mktemp(f"phongkit-{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}")
        try:
            if "variance" in reference.aovs:
                kwargs = {k: v for k, v in tolerances.items() if k in _Z_TEST_KEYS}
                return assert_unbiased(actual, reference, reference.aovs["variance"],
                                       output_dir=out, **kwargs)
            ref_variant = reference.attributes.get("variant")
            variant = _variant_of(actual) or _current_variant()
            if ref_variant and variant and ref_variant != variant:
                pytest.skip(f"reference {path.name} was rendered in {ref_variant} and this "
                            f"run uses {variant}; deterministic references are per variant "
                            f"(store a variance layer to compare across variants, or "
                            f"regenerate: {self.update_command()})")
            tol = Tolerances.of(**{**DEFAULT_TOLERANCES, **{
                k: v for k, v in tolerances.items() if k in _CLOSE_KEYS}})
            return assert_images_close(actual, reference, tol, output_dir=out,
                                       ignore_extra_layers=True)
        except ImagesDifferError as exc:
            self.config.stash[_DIFFS].append((self._request.node.nodeid, name, exc.files))
            raise ImagesDifferError(f"phongkit reference {name!r} ({path}):\n{exc}",
                                    exc.result, exc.files) from None


def _variant_of(image: object) -> str | None:
    variant = getattr(image, "variant", None)
    return variant if isinstance(variant, str) and variant else None


def _current_variant() -> str | None:
    """Mitsuba's active variant if Mitsuba is in use in this process, else None."""
    import sys

    mi = sys.modules.get("mitsuba")
    if mi is None:
        return None
    try:
        return mi.variant() or None
    except Exception:  # noqa: BLE001 - no variant set yet
        return None


@pytest.fixture
def phongkit_reference(request: pytest.FixtureRequest,
                       tmp_path_factory: pytest.TempPathFactory) -> ReferenceChecker:
    """Compare an image with ``tests/references/<name>.exr``:
    ``phongkit_reference(name, image)`` (see :mod:`phongkit.pytest_plugin`)."""
    return ReferenceChecker(request, tmp_path_factory)


@pytest.fixture
def phongkit_shader(tmp_path: Path):  # noqa: ANN201 - returns the grading function
    """Grade a user's GLSL fragment shader against local_phong:
    ``phongkit_shader(scene, shader, res=None, **options)``; returns the ShaderCheck."""
    from .raster.context import gl_available

    available, reason = gl_available()
    if not available:
        pytest.skip(reason)

    def grade(scene: object, shader: str | Path, *, res: object = None, **options: object):
        __tracebackhide__ = True
        import phongkit as pk

        from .raster.user_shader import check_shader

        loaded = pk.load_scene(scene, res=res) if isinstance(scene, (str, Path)) else scene
        check = check_shader(loaded, shader, output_dir=tmp_path / "shader-diff", **options)
        if not check.passed:
            pytest.fail(check.verdict, pytrace=False)
        return check

    return grade


def pytest_terminal_summary(terminalreporter, exitstatus: int,  # noqa: ANN001
                            config: pytest.Config) -> None:
    diffs = config.stash.get(_DIFFS, [])
    written = config.stash.get(_WRITTEN, [])
    if diffs:
        terminalreporter.section("phongkit image differences")
        for nodeid, name, files in diffs:
            terminalreporter.write_line(f"{nodeid}  (reference {name!r})")
            for label, file in files.items():
                terminalreporter.write_line(f"    {label:<10} {file}")
        nodes = " ".join(shlex.quote(nodeid) for nodeid in dict.fromkeys(d[0] for d in diffs))
        terminalreporter.write_line(f"if the new images are right, update their references "
                                    f"with: python -m pytest {nodes} {_UPDATE_OPTION}")
    if written:
        folders = sorted({str(Path(p).parent) for p in written})
        terminalreporter.section("phongkit references")
        terminalreporter.write_line(f"wrote {len(written)} reference(s) in {', '.join(folders)}")
