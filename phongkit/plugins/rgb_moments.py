"""The ``rgb_moments`` integrator: any integrator's image with its per-sample second
moments, per RGB channel."""

from __future__ import annotations

import mitsuba as mi


class RGBMomentsIntegrator(mi.SamplingIntegrator):
    r"""
    .. _integrator-rgb_moments:

    RGB moments (:monosp:`rgb_moments`)
    -----------------------------------

    .. pluginparameters::

     * - (nested)
       - |integrator|
       - The sampling integrator whose samples are measured (exactly one).

    Renders the nested integrator's image and, as the AOVs ``m2.R``, ``m2.G``, ``m2.B``,
    the mean of the squares of its samples, channel by channel: with a box filter the
    variance of a pixel mean is ``(m2 - mean^2) / (spp - 1)``. Mitsuba's own ``moment``
    integrator squares the samples in XYZ, which gives no RGB channel's variance; phongkit
    needs those for its per-pixel z-tests against Mitsuba's integrators.

    .. tabs::

        .. code-tab:: xml

            <integrator type="rgb_moments">
                <integrator type="direct"/>
            </integrator>
    """

    def __init__(self, props: mi.Properties) -> None:
        super().__init__(props)
        nested = [props[name] for name in props.keys()
                  if isinstance(props[name], mi.SamplingIntegrator)]
        if len(nested) != 1:
            raise ValueError(f"rgb_moments needs exactly one nested sampling integrator, "
                             f"got {len(nested)}")
        self.nested = nested[0]

    def aov_names(self) -> list[str]:
        return ["m2.R", "m2.G", "m2.B"]

    def sample(self, scene: mi.Scene, sampler: mi.Sampler, ray: mi.RayDifferential3f,
               medium: mi.Medium | None = None, active: mi.Bool = True
               ) -> tuple[mi.Color3f, mi.Bool, list[mi.Float]]:
        L, valid, _ = self.nested.sample(scene, sampler, ray, medium, active)
        L = mi.Color3f(L)
        return L, valid, [L.x * L.x, L.y * L.y, L.z * L.z]

    def to_string(self) -> str:
        return f"RGBMomentsIntegrator[nested={self.nested}]"


def register() -> None:
    mi.register_integrator("rgb_moments", RGBMomentsIntegrator)
