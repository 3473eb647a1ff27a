"""phongkit: what does the local Phong model leave out of the rendering equation?

    import phongkit as pk
    scene = pk.load_scene("cornell_box", res=128)
    img = pk.render(scene, "local", spp=64, seed=0)
    cmp = pk.compare(scene, spp=64, global_spp=1024)
    cmp.save("out/")
    rows = pk.sweep("integrating_sphere", {"rho": [0.2, 0.5, 0.8]}, out_dir="sweep/")

The names below are imported on first use: ``import phongkit`` (and the pytest plugin,
and the command line before it parses its arguments) does not load Mitsuba. The functions
live in modules of other names (``pk.render`` in :mod:`phongkit.rendering`, ``pk.compare``
in :mod:`phongkit.comparison`, ``pk.sweep`` in :mod:`phongkit.sweeps`), so importing a
module never shadows a function.
"""

from __future__ import annotations

import importlib

#: public name -> the module that defines it
_EXPORTS = {
    "init": "backend", "load_scene": "scenes", "bundled_scenes": "scenes", "Scene": "scenes",
    "render": "rendering", "Image": "rendering", "TECHNIQUES": "techniques",
    "compare": "comparison", "Comparison": "comparison", "PhongkitError": "errors",
    "sweep": "sweeps",
}
__all__ = [*_EXPORTS, "__version__"]


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("phongkit")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0.1.0"


def __getattr__(name: str) -> object:
    if name == "__version__":  # importlib.metadata costs ~30 ms: only when asked
        globals()[name] = _version()
        return globals()[name]
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'phongkit' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
