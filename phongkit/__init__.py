"""phongkit: what does the local Phong model leave out of the rendering equation?

    import phongkit as pk
    scene = pk.load_scene("cornell_box", res=128)
    img = pk.render(scene, "local", spp=64, seed=0)
    cmp = pk.compare(scene, spp=64, global_spp=1024)
    cmp.save("out/")
    rows = pk.sweep("integrating_sphere", {"rho": [0.2, 0.5, 0.8]}, out_dir="sweep/")
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("phongkit")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

from .backend import init  # noqa: E402
from .compare import Comparison, compare  # noqa: E402
from .errors import PhongkitError  # noqa: E402
from .render import TECHNIQUES, Image, render  # noqa: E402
from .scenes import Scene, bundled_scenes, load_scene  # noqa: E402
from .sweep import sweep  # noqa: E402  (Dask is imported when a sweep runs)

__all__ = ["init", "load_scene", "render", "compare", "sweep", "bundled_scenes", "Image", "Scene",
           "Comparison", "TECHNIQUES", "PhongkitError", "__version__"]
