"""Case 13: a wheel carries the bundled scenes; phongkit works installed from it.

Builds the wheel of this checkout, installs it (without dependencies) into a fresh
virtual environment that borrows this environment's dependencies through a ``.pth``
file, and runs the installed ``phongkit`` from another folder: ``phongkit scenes`` lists
every scene, ``phongkit report`` renders the default one (16x16, 2 spp).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

import phongkit.scenes

REPO = Path(__file__).resolve().parent.parent


def _run(args: list[str], **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=300, **kwargs)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The bin/ folder of a fresh venv with this checkout's wheel installed."""
    base = tmp_path_factory.mktemp("wheel")
    # This environment's setuptools and wheel when it has both (no download), else pip's
    # isolated build environment.
    local = all(importlib.util.find_spec(m) for m in ("setuptools", "wheel"))
    isolation = ["--no-build-isolation"] if local else []
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", *isolation,
                  "-w", str(base / "dist"), str(REPO)])
    assert built.returncode == 0, built.stderr
    wheel = next((base / "dist").glob("phongkit-*.whl"))

    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    site = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
    # The dependencies (Mitsuba & co., ~550 MB) come from this environment, phongkit not:
    # a plain path in a .pth file does not run this environment's editable-install hook.
    Path(site.stdout.strip(), "dependencies.pth").write_text(sysconfig.get_path("purelib"))
    pip = _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                "--no-deps", "--no-index", str(wheel)])
    assert pip.returncode == 0, pip.stderr
    return env_dir / "bin"


def test_case13_wheel_ships_the_scenes_and_runs_from_another_folder(installed, tmp_path):
    env = {**os.environ, "PYTHONPATH": "", "PHONGKIT_SCENES": ""}
    where = _run([str(installed / "python"), "-c",
                  "import phongkit, phongkit.scenes as s; print(phongkit.__file__); "
                  "print(s.SCENES_DIR)"], cwd=tmp_path, env=env)
    assert where.returncode == 0, where.stderr
    package, scenes_dir = where.stdout.split()
    assert str(installed.parent) in package and str(REPO) not in package
    assert str(installed.parent) in scenes_dir
    assert (Path(scenes_dir) / "meshes" / "teapot.ply").is_file()

    listed = _run([str(installed / "phongkit"), "scenes"], cwd=tmp_path, env=env)
    assert listed.returncode == 0, listed.stderr
    names = {line.split()[0] for line in listed.stdout.splitlines() if line.strip()}
    assert names == set(phongkit.scenes.bundled_scenes())

    report = _run([str(installed / "phongkit"), "report", "--res", "16", "--spp", "2",
                   "--global-spp", "4", "--no-cache", "-q", "-o", "out"], cwd=tmp_path, env=env)
    assert report.returncode == 0, report.stderr
    page = tmp_path / "out" / "cornell_box" / "index.html"
    assert page.is_file() and report.stdout.strip().endswith(page.as_uri())
    teapots = _run([str(installed / "phongkit"), "render", "teapots", "-t", "local",
                    "--res", "8", "--spp", "1", "-o", "t.exr"], cwd=tmp_path, env=env)
    assert teapots.returncode == 0, teapots.stderr  # the mesh came with the wheel
    from phongkit.raster.context import gl_available

    if gl_available()[0]:  # the GLSL shaders came with the wheel too
        frame = _run([str(installed / "phongkit"), "render", "cornell_box", "-t", "raster",
                      "--res", "24", "-o", "r.exr"], cwd=tmp_path, env=env)
        assert frame.returncode == 0 and "PASS" in frame.stdout, frame.stderr
