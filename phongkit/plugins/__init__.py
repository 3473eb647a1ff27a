"""phongkit's Mitsuba plugins: the ``phong`` BSDF and the ``local_phong`` integrator.

They know nothing of the comparison built on them. Their classes derive from
the *active* variant's ``mi.BSDF`` / ``mi.SamplingIntegrator``, so the modules
are (re)imported for each variant by :func:`register_all`, which
``phongkit.init`` calls after every variant switch.
"""

from __future__ import annotations

import importlib
import sys

#: The local_phong integrator's AOVs, each an RGB triple. The first four sum to
#: the image; ``ka`` is the ambient reflectance, which the best-fit ambient needs.
AOV_TERMS = ("ambient", "diffuse", "specular", "emission")
AOV_NAMES = (*AOV_TERMS, "ka")
FORMS = ("physical", "classic", "flat")
AREA_LIGHT_MODES = ("sample", "point")
LOBES = ("phong", "blinn")

_MODULES = ("phong_bsdf", "local_phong")  # in dependency order


def register_all() -> None:
    """(Re)define the plugin classes for the active variant and register them."""
    for name in _MODULES:
        qualified = f"{__name__}.{name}"
        module = sys.modules.get(qualified)
        module = importlib.reload(module) if module else importlib.import_module(qualified)
        module.register()
