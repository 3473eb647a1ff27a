"""phongkit's own corpus of Mitsuba features, held to issue 17's promise (docs/design.md 4.1).

Every scene under tests/corpus/ is a tiny (16x16) Mitsuba scene that exercises one feature:
each BSDF the llvm_ad_rgb variant has, wrappers nested two deep, each emitter, sensor, shape,
texture, reconstruction filter and sampler, media, polarization, scene parameters, several
sensors, a scene with lights and nothing else. For each, ``compare`` must either

* run, with both validations passing (``metrics["validation"][*]["passed"] is True``), or
* be refused by one line (a :class:`PhongkitError`) that names what is missing,

never a traceback, never a false "validation failed". ``EXPECTED`` states the behaviour
issue 17 asks for; where phongkit does not deliver it yet, the case is an ``xfail`` naming
the item of issue 17 that fixes it.

The comparisons run in two worker processes (spawned once per session, one per core): each
scene is a new Embree scene, so each compare compiles its own kernels, and compiling is
single-threaded. A worker that dies (an abort inside Mitsuba) fails the cases it held, not
the session.
"""

from __future__ import annotations

import concurrent.futures as futures
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

CORPUS = Path(__file__).resolve().parent / "corpus"
#: compare's settings for the corpus. At 16x16 the samples cost nothing; compiling the kernels
#: is what costs, and local_ao unrolls ceil(64 / spp) AO rays into its kernel: 64 spp keeps
#: it at one (spp=2 compiled 32 and took twice the CPU time per scene, measured).
SPP, GLOBAL_SPP = 64, 64
#: Longest a whole corpus run may take before the unfinished cases count as hung.
TIMEOUT_S = 1200


# ----------------------------------------------------------------------
#  What each scene must do (issue 17)
# ----------------------------------------------------------------------

@dataclass(frozen=True)
class Want:
    """The desired outcome: may it run (validations passing), may it be refused (and the
    refusal must then contain ``refused``), and what a run must record (a substring of
    metrics.json, or of a warning, e.g. the integrator a medium was rendered with)."""

    ran: bool = True
    refused: str | None = None
    records: str | None = None
    warns: str | None = None

    def __str__(self) -> str:
        ways = (["ran" + (f" recording {self.records!r}" if self.records else "")
                 + (f" warning {self.warns!r}" if self.warns else "")] if self.ran else [])
        ways += [f"refused: {self.refused}"] if self.refused else []
        return " or ".join(ways)


RAN = Want()


def refused(reason: str) -> Want:
    return Want(ran=False, refused=reason)


#: (scene, materials) -> (desired outcome, the issue-17 item that delivers it where it is
#: not delivered today, else None).
EXPECTED: dict[tuple[str, str], tuple[Want, str | None]] = {
    # ---------------- BSDFs ----------------
    **{(f"bsdf_{name}", "original"): (RAN, None) for name in (
        "diffuse", "dielectric", "thindielectric", "roughdielectric", "conductor",
        "roughconductor", "plastic", "roughplastic", "pplastic", "principled",
        "principledthin", "phong")},
    ("bsdf_hair", "original"): (RAN, None),
    # In an RGB variant Mitsuba's polarizer is a plain attenuator: running is honest too.
    ("bsdf_polarizer", "original"): (Want(refused="_polarized"), None),
    # ---------------- wrappers, two deep ----------------
    ("wrap_twosided_bumpmap", "original"): (RAN, None),
    ("wrap_normalmap_twosided", "original"): (RAN, None),
    ("wrap_mask_twosided", "original"): (Want(records="Mitsuba direct"), None),
    ("wrap_mask_two_lights", "original"): (Want(records="z-test against Mitsuba direct"), None),
    ("wrap_blendbsdf_twosided", "original"): (RAN, None),
    ("wrap_twosided_two_sides", "original"): (RAN, None),
    ("include_bsdf", "original"): (RAN, None),
    # ---------------- --materials phong: wrappers convert, the rest is kept ----------------
    **{(f"wrap_{name}", "phong"): (RAN, None) for name in (
        "twosided_bumpmap", "normalmap_twosided", "blendbsdf_twosided", "twosided_two_sides")},
    ("wrap_mask_twosided", "phong"): (Want(records="Mitsuba direct"), None),
    ("wrap_mask_two_lights", "phong"): (Want(records="z-test against Mitsuba direct"), None),
    ("include_bsdf", "phong"): (RAN, None),
    **{(f"bsdf_{name}", "phong"): (Want(records='"kept"'), None) for name in (
        "dielectric", "thindielectric", "pplastic", "principled", "hair")},
    ("shape_instance", "phong"): (RAN, None),
    # ---------------- emitters ----------------
    **{(f"emitter_{name}", "original"): (RAN, None) for name in (
        "spot", "directional", "area", "constant", "envmap", "projector", "directionalarea")},
    # (a point light: every bsdf_* scene; the independent sampler: every scene but sampler_*)
    **{(f"emitter_only_{name}", "original"): (Want(refused="no shapes"), None)
       for name in ("point", "constant")},
    ("lights_nine_with_other", "original"): (RAN, None),
    # An id keeps its key where it can be a channel name; a dot is escaped, so no key can
    # collide with another light's exact id (plugins.light_key).
    ("lights_dotted_ids", "original"): (Want(records='"light_keys": ["a%2Eb", "a_b", "a b"]'),
                                        None),
    ("light_very_bright", "original"): (Want(refused="overflow"), None),
    # ---------------- sensors ----------------
    ("sensor_orthographic", "original"): (RAN, None),
    ("sensor_thinlens", "original"): (RAN, None),
    ("sensors_several", "original"): (RAN, None),
    # ---------------- shapes (the sphere: every bsdf_* scene) ----------------
    **{(f"shape_{name}", "original"): (RAN, None) for name in (
        "obj", "ply", "disk", "cylinder", "rectangle", "cube", "bsplinecurve",
        "linearcurve", "sdfgrid", "instance")},
    # ---------------- textures ----------------
    **{(f"texture_{name}", "original"): (RAN, None) for name in (
        "bitmap", "checkerboard", "mesh_attribute")},
    # ---------------- filters: the validations must not depend on them ----------------
    ("filter_box", "original"): (RAN, None),
    **{(f"filter_{name}", "original"): (RAN, None)
       for name in ("gaussian", "tent", "lanczos", "mitchell", "catmullrom")},
    # ---------------- samplers ----------------
    **{(f"sampler_{name}", "original"): (RAN, None) for name in (
        "stratified", "multijitter", "orthogonal", "ldsampler")},
    # ---------------- media: refused naming the medium, or rendered with volpath -------------
    ("medium_in_dielectric", "original"): (Want(refused="medium", records="volpath"), None),
    ("medium_sensor", "original"): (Want(refused="medium", records="volpath"), None),
    # ---------------- variants: name the one that loads the scene ----------------
    ("polarized_stokes", "original"): (refused("_polarized"), None),
    # ---------------- parameters and the scene's own integrator ----------------
    ("param_spp_no_default", "original"): (refused("-D spp="), None),
    ("integrator_path", "original"): (RAN, None),
    ("integrator_local_phong", "original"): (RAN, None),
    ("integrator_light_paths", "original"): (Want(warns="max_depth"), None),
}


def _case_id(scene: str, materials: str) -> str:
    return scene if materials == "original" else f"{scene}[phong]"


CASES = [pytest.param(scene, materials, want, id=_case_id(scene, materials),
                      marks=[pytest.mark.xfail(reason=item, strict=False)] if item else [])
         for (scene, materials), (want, item) in EXPECTED.items()]


# ----------------------------------------------------------------------
#  Running one case (in a worker process)
# ----------------------------------------------------------------------

#: The checks every comparison must pass exactly: the local model against Mitsuba's path
#: tracer, and light_paths against Mitsuba's path (docs/design.md 3.9). The pipeline's check
#: (raster_vs_local) may also be "not applicable" (None, with its reason: a scene OpenGL
#: cannot draw, such as an environment light), never failed.
PHYSICS_CHECKS = ("local_shadowed_vs_direct", "light_paths_vs_path")


def _check_ok(name: str, check: dict) -> bool:
    if name in PHYSICS_CHECKS:
        return check.get("passed") is True
    return check.get("passed") is True or (check.get("passed") is None
                                           and bool(check.get("reason")))


@dataclass
class Outcome:
    """What compare did: ``ran`` (validations passed), ``validation failed``, ``refused``
    (a PhongkitError) or ``traceback`` (any other exception, or a dead worker)."""

    kind: str
    message: str
    metrics_json: str = ""
    warnings: tuple[str, ...] = ()
    seconds: float = 0.0

    def __str__(self) -> str:
        return f"{self.kind}: {self.message}"


def _init_worker() -> None:
    import phongkit as pk

    pk.init()


def run_case(scene: str, materials: str) -> Outcome:
    """load_scene + compare + save, classified."""
    import phongkit as pk
    from phongkit.errors import PhongkitError
    from phongkit.metrics import to_json

    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught, \
            tempfile.TemporaryDirectory() as out:
        warnings.simplefilter("always")
        try:
            loaded = pk.load_scene(CORPUS / f"{scene}.xml", materials=materials)
            comparison = pk.compare(loaded, spp=SPP, global_spp=GLOBAL_SPP)
            comparison.save(out)  # the EXRs' channel names and metrics.json too
        except PhongkitError as e:
            outcome = Outcome("refused", str(e))
        except Exception as e:  # what the corpus exists to catch
            root = e
            while root.__cause__ is not None:  # Dr.Jit's "(see above)": the first cause
                root = root.__cause__
            outcome = Outcome("traceback", f"{type(root).__name__}: {root}".strip())
        else:
            checks = comparison.metrics["validation"]
            failed = {name: check.get("method") for name, check in checks.items()
                      if not _check_ok(name, check)}
            outcome = Outcome("validation failed" if failed else "ran",
                              "; ".join(f"{k} passed={checks[k].get('passed')} ({v})"
                                        for k, v in failed.items()),
                              metrics_json=to_json(comparison.metrics, {}))
    outcome.warnings = tuple(str(w.message) for w in caught)
    outcome.seconds = time.perf_counter() - start
    return outcome


@pytest.fixture(scope="session")
def corpus_outcomes(request: pytest.FixtureRequest) -> dict[tuple[str, str], Outcome]:
    """The outcome of every corpus case this session selected, run on two workers."""
    wanted = [tuple(item.callspec.params[k] for k in ("scene", "materials"))
              for item in request.session.items
              if getattr(item, "originalname", "") == "test_corpus_scene"]
    outcomes: dict[tuple[str, str], Outcome] = {}
    context = multiprocessing.get_context("spawn")  # never fork a process that holds Dr.Jit
    with futures.ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1),
                                     mp_context=context, initializer=_init_worker) as pool:
        pending = {pool.submit(run_case, *case): case for case in wanted}
        try:
            for future in futures.as_completed(pending, timeout=TIMEOUT_S):
                try:
                    outcomes[pending[future]] = future.result()
                except futures.process.BrokenProcessPool as e:
                    outcomes[pending[future]] = Outcome("traceback", f"worker died: {e}")
        except futures.TimeoutError:
            for future, case in pending.items():
                outcomes.setdefault(case, Outcome("traceback", f"hung: not done in "
                                                               f"{TIMEOUT_S} s"))
                future.cancel()
    table = os.environ.get("PHONGKIT_CORPUS_TABLE")  # where to write today's outcomes
    if table:
        Path(table).write_text(json.dumps(
            {_case_id(*case): {"outcome": o.kind, "message": o.message,
                               "warnings": list(o.warnings), "seconds": round(o.seconds, 2)}
             for case, o in outcomes.items()}, indent=1))
    return outcomes


# ----------------------------------------------------------------------
#  The tests
# ----------------------------------------------------------------------

def test_every_corpus_scene_has_an_expectation() -> None:
    scenes = {path.stem for path in CORPUS.glob("*.xml")}
    assert scenes == {scene for scene, _ in EXPECTED}


def test_corpus_is_small() -> None:
    size = sum(path.stat().st_size for path in CORPUS.rglob("*") if path.is_file())
    assert size < 1 << 20


@pytest.mark.parametrize(("scene", "materials", "want"), CASES)
def test_corpus_scene(scene: str, materials: str, want: Want,
                      corpus_outcomes: dict[tuple[str, str], Outcome]) -> None:
    """compare runs with both validations passing, or refuses by one line naming why."""
    outcome = corpus_outcomes[scene, materials]
    assert outcome.kind in ("ran", "refused"), f"{scene}: {outcome}"
    if outcome.kind == "refused":
        assert "\n" not in outcome.message, f"{scene}: a refusal must be one line: {outcome}"
        assert want.refused is not None, f"{scene} must run, but: {outcome}"
        assert want.refused in outcome.message, (f"{scene}: the refusal must name "
                                                 f"{want.refused!r}: {outcome}")
        return
    assert want.ran, f"{scene} must be refused ({want}), but it ran"
    if want.records:
        compact = json.dumps(json.loads(outcome.metrics_json))  # lists on one line
        assert want.records in compact, f"{scene}: metrics.json must record {want.records!r}"
    if want.warns:
        assert any(want.warns in w for w in outcome.warnings), (
            f"{scene}: expected a warning naming {want.warns!r}, got {outcome.warnings}")


# ----------------------------------------------------------------------
#  The command line: exit codes, and one `phongkit: error:` line for a refusal
# ----------------------------------------------------------------------

def _phongkit(*args: str, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "phongkit", "compare", *args, "-o", str(out),
                           "--spp", str(SPP), "--global-spp", str(GLOBAL_SPP), "--no-cache",
                           "-q"], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize(("scene", "names"), [
    pytest.param("param_spp_no_default", "-D spp="),
    pytest.param("polarized_stokes", "_polarized"),
])
def test_cli_refuses_in_one_line(scene: str, names: str, tmp_path: Path) -> None:
    result = _phongkit(str(CORPUS / f"{scene}.xml"), out=tmp_path / "out")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("phongkit: error: "), result.stderr
    assert names in lines[0]


@pytest.mark.parametrize(("args", "may_refuse"), [
    pytest.param(("emitter_only_point",), True, id="emitter_only"),
    pytest.param(("param_spp_no_default", "-D", "spp=2"), False, id="define_spp"),
    pytest.param(("sensors_several", "--sensor", "1"), False, id="second_sensor"),
    pytest.param(("filter_gaussian",), False, id="gaussian"),
])
def test_cli_runs(args: tuple[str, ...], may_refuse: bool, tmp_path: Path) -> None:
    """Exit 0 with a metrics.json whose validations passed (or, where refusing is honest,
    exit 2 with one line)."""
    result = _phongkit(str(CORPUS / f"{args[0]}.xml"), *args[1:], out=tmp_path / "out")
    if may_refuse and result.returncode == 2:
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("phongkit: error: "), result.stderr
        return
    assert result.returncode == 0, result.stderr
    checks = json.loads((tmp_path / "out" / "metrics.json").read_text())["validation"]
    assert all(_check_ok(name, check) for name, check in checks.items()), checks
