"""phongkit's Mitsuba plugins: the ``phong`` BSDF and the ``local_phong`` integrator.

They know nothing of the comparison built on them. Mitsuba registers plugins
per variant: call :func:`register_all` after every ``mi.set_variant``
(``phongkit.init`` does).
"""

from . import local_phong, phong_bsdf


def register_all() -> None:
    """Register the plugins for the active Mitsuba variant."""
    phong_bsdf.register()
    local_phong.register()
