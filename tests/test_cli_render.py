"""`phongkit render` and the one-line errors of the CLI; the LLVM check."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import FLOOR_AND_BOX, POINT, run_cli

from phongkit.cli import main
from phongkit.exr import read_exr

LIGHT = POINT.format(id="key", pos="1, 3, 1", I="10")



def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("phongkit: error: ")
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_render_writes_float32_exr_with_provenance(make_scene, tmp_path, capsys):
    scene = make_scene(FLOOR_AND_BOX + LIGHT)
    out = tmp_path / "out" / "local.exr"
    code, stdout, _ = run_cli(["render", str(scene), "-t", "local", "--spp", "2",
                               "--res", "24x16", "-o", str(out)], capsys)
    assert code == 0 and str(out) in stdout
    image = read_exr(out)
    assert image.rgb.shape == (16, 24, 3) and image.rgb.dtype == np.float32
    assert image.rgb.max() > 0.01
    assert set(image.aovs) >= {"ambient", "diffuse", "specular", "emission"}
    assert image.attributes["technique"] == "local" and image.attributes["spp"] == 2
    assert image.attributes["variant"].endswith("_rgb") and image.attributes["scene_hash"]
    assert list(out.parent.iterdir()) == [out]  # no temporary files left beside it


def test_help(capsys):
    code, out, _ = run_cli(["--help"], capsys)
    assert code == 0 and "render" in out and "scenes" in out


@pytest.mark.parametrize(("args", "needles"), [
    (["render", "no_such_scene", "-t", "local"], ["unknown scene 'no_such_scene'"]),
    (["render", "missing.xml", "-t", "local"], ["missing.xml does not exist"]),
    (["render", "{scene}", "-t", "phong"], ["unknown technique 'phong'", "local_shadowed"]),
    (["render", "{scene}", "-t", "local", "--spp", "0"], ["spp must be a positive integer"]),
    (["render", "{scene}", "-t", "local", "--spp", "-4"], ["spp must be a positive integer"]),
    (["render", "{scene}", "-t", "local", "--res", "0x10"], ["resolution 0x10"]),
    (["render", "{scene}", "-t", "local", "--res", "big"], ["resolution 'big'"]),
    (["render", "{scene}", "-t", "local", "-o", "{file}/x.exr"], ["is not a writable folder"]),
    (["render", "{scene}", "-t", "local", "-o", "/proc/x.exr"], ["/proc is not a writable"]),
    (["render", "{scene}"], ["Missing option '-t'"]),
    (["render", "{malformed}", "-t", "local"], ["not well-formed XML"]),
    (["render", "{unknown_plugin}", "-t", "local"], ["Plugin \"nosuchbsdf\" not found"]),
    (["render", "{missing_mesh}", "-t", "local"], ["gone.ply", "file not found"]),
    (["render", "{bad_material}", "-t", "local"], ["would create energy"]),
    (["render", "{bad_integrator}", "-t", "local"], ["form must be one of"]),
])
def test_bad_input_is_one_line_exit_2(make_scene, tmp_path, capsys, args, needles):
    paths = {
        "scene": make_scene(FLOOR_AND_BOX + LIGHT),
        "file": tmp_path / "a_file",
        "malformed": tmp_path / "malformed.xml",
        "unknown_plugin": make_scene('<shape type="sphere"><bsdf type="nosuchbsdf"/></shape>',
                                     name="unknown"),
        "missing_mesh": make_scene('<shape type="ply"><string name="filename" '
                                   'value="gone.ply"/></shape>', name="mesh"),
        "bad_material": make_scene('<shape type="sphere"><bsdf type="phong"><float '
                                   'name="diffuse_reflectance" value="0.9"/></bsdf></shape>',
                                   name="material"),
        "bad_integrator": make_scene(LIGHT, name="integrator", integrator=(
            '<integrator type="local_phong"><string name="form" value="gouraud"/></integrator>')),
    }
    paths["file"].write_text("not a folder")
    paths["malformed"].write_text('<scene version="3.0.0"><shape type="sphere">')
    out_dir = tmp_path / "outputs"
    out_dir.mkdir()
    args = [a.format(**paths) for a in args]
    if "-o" not in args:
        args += ["-o", str(out_dir / "x.exr")]
    code, _, err = run_cli(args, capsys)
    assert_one_line_error(code, err, *needles)
    assert list(out_dir.iterdir()) == []  # nothing half-written


def test_interrupted_render_leaves_no_file(make_scene, tmp_path, capsys, monkeypatch):
    import importlib

    render_module = importlib.import_module("phongkit.rendering")  # the module, not pk.render

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(render_module.mi, "render", interrupted)
    out = tmp_path / "x.exr"
    with pytest.raises(SystemExit) as info:
        main(["render", str(make_scene(FLOOR_AND_BOX + LIGHT)), "-t", "local", "-o", str(out)])
    assert info.value.code == 130
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists()


# ----------------------------------------------------------------------
#  LLVM detection: a process that would crash in Dr.Jit gets one line instead
# ----------------------------------------------------------------------

def _cli_subprocess(tmp_path: Path, env_extra: dict) -> subprocess.CompletedProcess:
    scene = tmp_path / "s.xml"
    from conftest import scene_xml

    scene.write_text(scene_xml(LIGHT))
    env = {**os.environ, **env_extra}
    return subprocess.run([sys.executable, "-m", "phongkit.cli", "render", str(scene), "-t",
                           "local", "--variant", "llvm_ad_rgb", "-o", str(tmp_path / "o.exr")],
                          capture_output=True, text=True, env=env, timeout=120)


def test_missing_llvm_is_reported_with_the_fix(tmp_path):
    result = _cli_subprocess(tmp_path, {"DRJIT_LIBLLVM_PATH": str(tmp_path / "libLLVM-none.so")})
    assert result.returncode == 2, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("phongkit: error: Dr.Jit could not use the libLLVM at")
    assert "apt-get install -y libllvm19" in last


OLD_LLVM = sorted(p for p in Path("/usr/lib/x86_64-linux-gnu").glob("libLLVM-1[56].so.1")
                  if p.resolve().exists())


@pytest.mark.skipif(not OLD_LLVM, reason="no libLLVM 15/16 on this machine to test with")
def test_too_old_llvm_is_reported_with_the_fix(tmp_path):
    result = _cli_subprocess(tmp_path, {"DRJIT_LIBLLVM_PATH": str(OLD_LLVM[0])})
    assert result.returncode == 2, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert "crashes its LLVM backend" in last and "apt-get install -y libllvm19" in last
    assert not (tmp_path / "o.exr").exists()


def test_render_global_is_light_paths_and_path_is_mitsubas_own(make_scene, tmp_path, capsys):
    """`-t global` writes the light-path layers; `-t path` renders the same pixels."""
    scene = str(make_scene(FLOOR_AND_BOX + LIGHT, res=16))
    outputs = {}
    for technique in ("global", "path"):
        out = tmp_path / f"{technique}.exr"
        code, _, _ = run_cli(["render", scene, "-t", technique, "--spp", "8", "--seed", "3",
                              "-o", str(out)], capsys)
        assert code == 0
        outputs[technique] = read_exr(out)
    ours, theirs = outputs["global"], outputs["path"]
    np.testing.assert_array_equal(ours.rgb, theirs.rgb)
    assert {"bounce.2", "light.key.indirect", "whitted", "variance"} <= set(ours.aovs)
    assert not theirs.aovs
    code, _, _ = run_cli(["render", scene, "-t", "path", "--max-depth", "2", "--spp", "8",
                          "--seed", "3", "-o", str(tmp_path / "path2.exr")], capsys)
    code, _, _ = run_cli(["render", scene, "-t", "direct", "--spp", "8", "--seed", "3",
                          "-o", str(tmp_path / "direct.exr")], capsys)
    np.testing.assert_array_equal(read_exr(tmp_path / "path2.exr").rgb,
                                  read_exr(tmp_path / "direct.exr").rgb)


def test_max_depth_is_for_path_traced_techniques(make_scene, capsys):
    scene = str(make_scene(FLOOR_AND_BOX + LIGHT, res=16))
    code, _, err = run_cli(["render", scene, "-t", "local", "--max-depth", "3"], capsys)
    assert_one_line_error(code, err, "--max-depth applies to direct, global and path")
    code, _, err = run_cli(["render", scene, "-t", "global", "--max-depth", "-2"], capsys)
    assert_one_line_error(code, err, "--max-depth must be -1")


# ----------------------------------------------------------------------
#  The technique registry drives -t (issue 19, bugs 4 and 6)
# ----------------------------------------------------------------------

def test_technique_help_lists_every_registered_technique(capsys):
    from phongkit.techniques import TECHNIQUES

    code, out, _ = run_cli(["render", "--help"], capsys)
    assert code == 0
    text = " ".join(out.split())  # click wraps the help
    for technique in TECHNIQUES.values():  # local_ao was missing from the hard-coded help
        assert technique.name in text and " ".join(technique.help.split()) in text


def test_help_and_choices_load_no_renderer():
    code = ("import sys; from phongkit.cli import main\n"
            "try:\n    main(['render', '--help'])\nexcept SystemExit:\n    pass\n"
            "assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_render_loads_its_integrator_once(make_scene, tmp_path, capsys, monkeypatch):
    import mitsuba as mi

    loaded = []
    load_dict = mi.load_dict

    def counting(config, *args, **kwargs):
        if isinstance(config, dict) and config.get("type") == "local_phong":
            loaded.append(config)
        return load_dict(config, *args, **kwargs)

    monkeypatch.setattr(mi, "load_dict", counting)
    code, _, _ = run_cli(["render", str(make_scene(FLOOR_AND_BOX + LIGHT, res=8)), "-t",
                          "local", "--spp", "1", "-o", str(tmp_path / "x.exr")], capsys)
    assert code == 0
    assert len(loaded) == 1  # the CLI's own copy of the budget check loaded it a second time


def test_render_budget_is_checked_by_render_itself(make_scene, tmp_path, capsys):
    scene = str(make_scene(FLOOR_AND_BOX + LIGHT, res=8))
    code, _, err = run_cli(["render", scene, "-t", "local", "--res", "16384x16384", "--spp",
                            "64", "-o", str(tmp_path / "x.exr")], capsys)
    assert_one_line_error(code, err, "too big", "2^32")
    assert not (tmp_path / "x.exr").exists()


def test_report_checks_every_page_file_before_rendering(make_scene, tmp_path, capsys,
                                                        monkeypatch):
    """The CLI checked 3 of the page's ~30 files; now the report's own list (issue 19)."""
    import importlib

    compare_module = importlib.import_module("phongkit.comparison")  # not pk.compare
    scene = make_scene(FLOOR_AND_BOX + LIGHT, res=8)
    out = tmp_path / "report"
    (out / Path(scene).stem / "images" / "ladder_whitted.png").mkdir(parents=True)

    def no_render(*args, **kwargs):
        raise AssertionError("rendered before the output was checked")

    monkeypatch.setattr(compare_module, "compare", no_render)
    code, _, err = run_cli(["report", str(scene), "-o", str(out), "--spp", "1"], capsys)
    assert_one_line_error(code, err, "ladder_whitted.png")
