"""The ``local_phong`` integrator: the local (Phong) illumination model."""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from . import (
    AOV_TERMS,
    AREA_LIGHT_MODES,
    FORMS,
    OTHER_KEY,
    film_scatter_as_without_aovs,
    light_key,
    light_keys,
    padded_aov_names,
    parse_groups,
    resolve_light_names,
    rgb_values,
)
from .phong_bsdf import PhongBSDF, local_query

#: The AOV groups: the Phong terms, the ambient reflectance ka, the per-light terms and
#: the second moment (``ao`` comes with ambient_occlusion).
AOV_GROUPS = ("terms", "ka", "lights", "moments")

#: The passes a render can write besides its own image, from the same samples (AOVs):
#: ``shadowed`` what ``shadows=true, ambient=0`` renders, ``occluded`` the ambient weighted
#: by ambient occlusion (what ``shadows=true, ambient_occlusion=true`` adds to it).
PASSES = ("shadowed", "occluded")

#: Per-light overrides of the classic model: ``<rgb name="Id_KEY" .../>`` for the
#: emitter whose key (or id) is KEY (the slides' nine light coefficients).
OVERRIDE_PREFIXES = ("Ia_", "Id_", "Is_")


class LocalPhongIntegrator(mi.SamplingIntegrator):
    r"""
    .. _integrator-local_phong:

    Local Phong illumination (:monosp:`local_phong`)
    ------------------------------------------------

    .. pluginparameters::

     * - form
       - |string|
       - ``physical``: :math:`L = L_e + k_a I_a + \sum_l V_l f_r(l, v) \max(0, n.l) E_l`;
         ``classic``: the slides' Phong sum
         :math:`L = L_e + k_a I_a + \sum_l V_l\,a_l(d)/\pi\,[k_d \max(0,n.l) I_{d,l} +
         k_s \max(0, r.v)^\alpha I_{s,l}]`;
         ``flat``: :math:`L = k_d` (the ``glColor`` sphere). (Default: ``physical``)
     * - ambient
       - |spectrum|
       - Ambient intensity :math:`I_a`, times each surface's :math:`k_a`. (Default: 0)
     * - shadows
       - |bool|
       - Trace a shadow ray per light (:math:`V_l`); off, every light reaches every
         surface that faces it, which is what the local model does. (Default: |false|)
     * - area_lights
       - |string|
       - ``sample``: integrate each area or environment light's unoccluded light by
         sampling it once per camera sample (still local, Monte Carlo noise);
         ``point``: collapse each planar area light to a point light at its centre with
         intensity :math:`L_e A \cos\theta_e`. (Default: ``sample``)
     * - kc, kl, kq
       - |float|
       - Classic distance attenuation :math:`a_l(d) = 1/(k_c + k_l d + k_q d^2)` in place
         of :math:`1/d^2` (``classic`` only; directional and environment lights are not
         attenuated). (Default: 0, 0, 1)
     * - Ia_KEY, Id_KEY, Is_KEY
       - |spectrum|
       - Per-light coefficients for the emitter whose channel key is KEY (its id, unless the
         id has a ``.`` or ``%`` or is ``other`` or a number: see ``light_key``; an id
         with a dot may also be written as it is, ``Is_a.b``): ``Ia_KEY`` adds to
         :math:`I_a` (unattenuated, unshadowed: ambient stands for light that has already
         bounced around); ``Id_KEY`` and ``Is_KEY`` replace the light's intensity in the
         diffuse and specular terms of the ``classic`` form (in the units of the emitter's
         own ``intensity``/``irradiance``/``radiance``; a spot light keeps its cone).
         Unset, :math:`I_{d,l} = I_{s,l}` = the light's intensity. A KEY that names no
         emitter of the scene is an error.
     * - hide_emitters
       - |bool|
       - Hide directly visible emitters. (Default: |false|)
     * - light
       - |int|
       - Sum only the light with this index in ``scene.emitters()`` (-1: all). Used to
         split the shadow term per light. (Default: -1)
     * - aovs
       - |string|
       - The AOV groups to write, comma-separated: ``terms`` (``ambient``, ``diffuse``,
         ``specular``, ``emission``, summing to the image), ``ka`` (the ambient
         reflectance, for fitting :math:`I_a`), ``lights`` (``diffuse.KEY`` and
         ``specular.KEY`` per light, KEY the emitter's channel key (its id where the id can
         be one, else an escaped form, ``%2E`` for a dot; its index if it has none), lights
         past ``light_groups`` in ``other``: the image is then an exact linear combination of
         the light intensities), ``moments`` (``m2``, the per-sample second moment of the
         image: with a box filter the variance of a pixel mean is (m2 - mean^2) /
         (spp - 1)); ``all`` or ``none``. (Default: ``terms``)
     * - light_groups
       - |int|
       - Lights with AOVs of their own. (Default: 8)
     * - ambient_occlusion
       - |bool|
       - Weigh the ambient term by ambient occlusion, :math:`k_a I_a AO(x)`: the
         cosine-weighted fraction of directions that leave x unoccluded within
         ``ao_distance`` (Mitsuba 0.6's ``ao`` integrator), written as the ``ao`` AOV.
         Its rays are traced after the lights', so the lights see the same samples as
         without it. (Default: |false|)
     * - ao_distance
       - |float|
       - Length of the ambient occlusion rays. (Default: the scene's bounding-sphere
         radius)
     * - ao_samples
       - |int|
       - Ambient occlusion rays per camera sample. (Default: 1)
     * - passes
       - |string|
       - Further renders written from the same samples, as AOVs (comma-separated):
         ``shadowed``, what ``shadows=true, ambient=0`` renders: ``shadowed`` (its image)
         and, for the groups of ``aovs`` that apply, ``shadowed.diffuse``,
         ``shadowed.specular``, ``shadowed.diffuse.KEY``, ``shadowed.specular.KEY``,
         ``shadowed.m2``; ``occluded``, what ``shadows=true, ambient_occlusion=true``
         renders: ``occluded`` (its image), ``occluded.ambient`` (:math:`k_a I_a AO`) and
         ``occluded.ao``. A pass sees the camera, light and AO samples its own render
         would and sums them in the same order, so one render gives all three, the same
         pixels bit for bit (measured, box filter). (Default: none)

    :math:`E_l` is what Mitsuba's ``Emitter.sample_direction`` returns: the irradiance at
    normal incidence (:math:`I/d^2` for a point light, times the cone falloff for a spot,
    the irradiance of a directional light, radiance over pdf for sampled area lights).
    The ``physical`` form evaluates any Mitsuba BSDF through ``bsdf.eval``, so with
    ``shadows=true`` it computes the same integral as Mitsuba's ``path`` at
    ``max_depth=2`` (bitwise for one delta light). The ``classic`` form reads
    :math:`k_d, k_s, \alpha` from ``phong`` BSDFs, also inside Mitsuba's wrappers
    (``twosided``, ``normalmap``, ``bumpmap``, ``mask``, ``blendbsdf``: through the
    wrapper's ``eval``, so a blend blends the terms and a normal map perturbs them), and
    uses the diffuse reflectance of any other BSDF (no highlight). The :math:`1/\pi` keeps
    it in the same radiometric units: with :math:`k_q = 1` its diffuse term equals the
    physical one. :math:`k_a` is the ``phong`` BSDF's ``ambient_reflectance`` (inside
    wrappers too) or the diffuse reflectance of other BSDFs. A scene without shapes renders
    its directly seen emitters only.

    In the ``physical`` form the ``diffuse`` AOV is the BSDF's diffuse component and
    ``specular`` everything else it reflects. The AOV list is padded with zero channels to a
    power-of-two film: with any other channel count Mitsuba's film rounds the image
    differently from a render without AOVs (by up to 1 ulp), and ``shadows=true`` must
    agree with ``path`` bit for bit.

    .. tabs::

        .. code-tab:: xml

            <integrator type="local_phong">
                <string name="form" value="classic"/>
                <rgb name="ambient" value="0.05"/>
                <float name="kc" value="1"/> <float name="kq" value="0.1"/>
                <rgb name="Is_key" value="2, 2, 2"/>
            </integrator>
    """

    def __init__(self, props: mi.Properties) -> None:
        super().__init__(props)
        self.form = str(props.get("form", "physical"))
        self.shadows = bool(props.get("shadows", False))
        self.area_lights = str(props.get("area_lights", "sample"))
        self.hide_emitters = bool(props.get("hide_emitters", False))
        self.aovs = parse_groups(props.get("aovs", "terms"), AOV_GROUPS,
                                 "local_phong integrator: aovs")
        self.light_groups = int(props.get("light_groups", 8))
        self.ambient_occlusion = bool(props.get("ambient_occlusion", False))
        self.ao_samples = int(props.get("ao_samples", 1))
        distance = props.get("ao_distance", None)
        self.ao_distance = None if distance is None else float(distance)
        self.passes = parse_groups(props.get("passes", "none"), PASSES,
                                   "local_phong integrator: passes")
        self.light = int(props.get("light", -1))
        self.kc = float(props.get("kc", 0.0))
        self.kl = float(props.get("kl", 0.0))
        self.kq = float(props.get("kq", 1.0))
        self.Ia = _color(props.get("ambient", 0.0), "ambient")
        self.overrides: dict[str, dict[str, list[float]]] = {p: {} for p in OVERRIDE_PREFIXES}
        for key in props.keys():
            for prefix in OVERRIDE_PREFIXES:
                if key.startswith(prefix) and len(key) > len(prefix):
                    # A dotted name is an id (keys have no dots): stored as its key, which
                    # load_dict accepts (it reads dots as paths into nested dicts).
                    name = key[len(prefix):]
                    name = light_key(name, -1) if "." in name else name
                    self.overrides[prefix][name] = _color(props.get(key), key)
        self._validate()
        # Bound to a scene by render(): the per-light AOV keys and the film's channels.
        self.keys: list[str] = []
        self.has_other = False
        self.override_lights: dict[str, dict[int, list[float]]] = {}
        self.film_channels = 4
        self.ao_reach = 1.0

    @property
    def config(self) -> dict:
        """The properties this integrator was built from, as a ``load_dict`` mapping."""
        config = {
            "type": "local_phong", "form": self.form, "shadows": self.shadows,
            "area_lights": self.area_lights, "hide_emitters": self.hide_emitters,
            "aovs": ",".join(g for g in AOV_GROUPS if g in self.aovs) or "none",
            "light_groups": self.light_groups, "ambient_occlusion": self.ambient_occlusion,
            "ao_samples": self.ao_samples, "light": self.light,
            "passes": ",".join(p for p in PASSES if p in self.passes) or "none",
            "kc": self.kc, "kl": self.kl, "kq": self.kq,
            "ambient": _rgb(self.Ia),
        }
        if self.ao_distance is not None:
            config["ao_distance"] = self.ao_distance
        for prefix, per_light in self.overrides.items():
            config.update({prefix + key: _rgb(value) for key, value in per_light.items()})
        return config

    def _validate(self) -> None:
        if self.form not in FORMS:
            _reject(f"form must be one of {', '.join(FORMS)}, got {self.form!r}")
        if self.area_lights not in AREA_LIGHT_MODES:
            _reject(f"area_lights must be 'sample' or 'point', got {self.area_lights!r}")
        coeffs = (self.kc, self.kl, self.kq)
        if any(not math.isfinite(k) or k < 0 for k in coeffs) or sum(coeffs) == 0:
            _reject(f"attenuation kc, kl, kq = {coeffs} must be >= 0 and not all 0")
        if self.ao_samples < 1:
            _reject(f"ao_samples must be >= 1, got {self.ao_samples}")
        if self.ao_distance is not None and not (math.isfinite(self.ao_distance)
                                                 and self.ao_distance > 0):
            _reject(f"ao_distance must be a positive length, got {self.ao_distance}")
        if self.form != "classic" and (self.overrides["Id_"] or self.overrides["Is_"]):
            _reject("per-light Id_/Is_ overrides apply to form='classic' only; "
                    "set <string name=\"form\" value=\"classic\"/>")

    # ------------------------------------------------------------------
    #  Channels
    # ------------------------------------------------------------------

    def render(self, scene: mi.Scene, sensor: mi.Sensor | int = 0, seed: int = 0,
               spp: int = 0, develop: bool = True, evaluate: bool = True) -> mi.TensorXf:
        """Bind the scene's lights (per-light AOVs) and film, then render as usual."""
        film = (sensor if isinstance(sensor, mi.Sensor) else scene.sensors()[sensor]).film()
        emitters = list(scene.emitters())
        self.bind_overrides(emitters)
        self.keys = light_keys(emitters)[: self.light_groups]
        self.has_other = len(emitters) > self.light_groups
        self.film_channels = film.base_channels_count() + 1
        self.ao_reach = (self.ao_distance if self.ao_distance is not None
                         else float(scene.bbox().bounding_sphere().radius))
        with film_scatter_as_without_aovs(film, len(self.aov_names())):
            return super().render(scene, sensor, seed, spp, develop, evaluate)

    def bind_overrides(self, emitters: list[mi.Emitter]) -> None:
        """Resolve the Ia_/Id_/Is_ names to the scene's emitters; a name of none is an
        error naming the ids there are."""
        self.override_lights = {}
        for prefix, per_light in self.overrides.items():
            index = resolve_light_names(list(per_light), emitters,
                                        f"local_phong integrator: {prefix}KEY override")
            self.override_lights[prefix] = {index[n]: v for n, v in per_light.items()}

    def channel_names(self) -> list[str]:
        """The RGB AOVs written, without padding."""
        names = list(AOV_TERMS) if "terms" in self.aovs else []
        if "ka" in self.aovs:
            names.append("ka")
        if self.ambient_occlusion:
            names.append("ao")
        if "lights" in self.aovs:
            keys = self.keys + ([OTHER_KEY] if self.has_other else [])
            names += [f"{term}.{key}" for key in keys for term in ("diffuse", "specular")]
        if "moments" in self.aovs:
            names.append("m2")
        if "shadowed" in self.passes:
            names += ["shadowed"] + [f"shadowed.{name}" for name in names
                                     if name.startswith(("diffuse", "specular", "m2"))]
        if "occluded" in self.passes:
            names += ["occluded", "occluded.ambient", "occluded.ao"]
        return names

    def aov_names(self) -> list[str]:
        return padded_aov_names(self.channel_names(), self.film_channels)

    # ------------------------------------------------------------------
    #  The local model, per camera ray
    # ------------------------------------------------------------------

    def sample(self, scene: mi.Scene, sampler: mi.Sampler, ray: mi.RayDifferential3f,
               medium: mi.Medium | None = None, active: bool = True
               ) -> tuple[mi.Color3f, mi.Bool, list[mi.Float]]:
        # ---------------- primary hit (as Mitsuba's path tracer does it) ----------------
        si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True, active=active)
        hit = active & si.is_valid()
        valid = hit | (mi.Bool(not self.hide_emitters and scene.environment() is not None))

        # ---------------- emission L_e ----------------
        Le = mi.Color3f(0)
        emitter_hit = si.emitter(scene)
        if not self.hide_emitters and emitter_hit is not None:  # None: a scalar-variant miss
            Le = emitter_hit.eval(si, active)
        # Nothing to shade: a scene without shapes (its BSDF pointers are all null) or a
        # scalar-variant miss (si.bsdf would crash). Only the emitters seen directly remain.
        if not scene.shapes() or (isinstance(hit, bool) and not hit):
            return Le, valid, self._emission_only(Le, valid)
        n_groups = len(self.keys) + self.has_other if "lights" in self.aovs else 0
        per_light = [mi.Color3f(0) for _ in range(2 * n_groups)]
        bsdf = si.bsdf(ray)

        # ---------------- ambient k_a I_a ----------------
        ka = dr.select(hit, _dispatch(bsdf, _ambient_reflectance, si, hit), 0)
        Ia = _kernel_input(self.Ia) + sum(
            (_kernel_input(c) for c in self.overrides["Ia_"].values()), mi.Color3f(0))
        ambient = ka * Ia

        diffuse, specular, direct = mi.Color3f(0), mi.Color3f(0), mi.Color3f(0)
        # the shadowed pass: the same sums with V_l (what shadows=true gives)
        shadowed = {"diffuse": mi.Color3f(0), "specular": mi.Color3f(0),
                    "direct": mi.Color3f(0), "lights": [mi.Color3f(0) for _ in per_light]}
        trace_shadows = self.shadows or bool(self.passes)
        if self.form == "flat":
            Le, ambient = mi.Color3f(0), mi.Color3f(0)
            diffuse = direct = dr.select(hit, _dispatch(bsdf, _diffuse_reflectance, si, hit), 0)
            shadowed.update(diffuse=diffuse, direct=direct)
        else:
            # ---------------- sum over the lights (unrolled into one kernel) -------------
            emitters = scene.emitters()
            if self.light >= len(emitters):
                _reject(f"light index {self.light} is out of range: the scene has "
                        f"{len(emitters)} emitters")
            for index, emitter in enumerate(emitters):
                if self.light >= 0 and index != self.light:
                    continue
                ds, E_l = self._sample_light(emitter, si, sampler.next_2d(), hit)
                if trace_shadows:  # V_l = 0 where the shadow ray is blocked
                    blocked = scene.ray_test(si.spawn_ray_to(ds.p), hit)
                    if self.shadows:
                        E_l = dr.select(blocked, 0, E_l)
                wo = si.to_local(ds.d)
                if self.form == "physical":
                    terms_l = self._physical_terms(bsdf, si, wo, E_l, hit)
                else:
                    terms_l = self._classic_terms(index, emitter, bsdf, si, wo, ds, E_l, hit)
                d_l, s_l, direct_l = terms_l
                diffuse += d_l
                specular += s_l
                direct += direct_l
                g = min(index, n_groups - 1)  # past light_groups: the "other" group
                if n_groups:
                    per_light[2 * g] += d_l
                    per_light[2 * g + 1] += s_l
                if self.passes:
                    # the terms are linear in E_l: V_l E_l gives V_l times each
                    d_l, s_l, direct_l = (dr.select(blocked, 0, t) for t in terms_l)
                    shadowed["diffuse"] += d_l
                    shadowed["specular"] += s_l
                    shadowed["direct"] += direct_l
                    if n_groups:
                        shadowed["lights"][2 * g] += d_l
                        shadowed["lights"][2 * g + 1] += s_l

        # ---------------- ambient occlusion, after the lights' samples ----------------
        ao = mi.Float(1)
        if self.ambient_occlusion or "occluded" in self.passes:
            ao = self._ambient_occlusion(scene, si, sampler, hit)
        occluded_ambient = ambient * ao
        if self.ambient_occlusion:
            ambient = occluded_ambient

        # ---------------- L = Le + ka Ia + sum_l V_l (diffuse_l + specular_l) ------------
        L = Le + ambient + direct
        channels = [ambient, diffuse, specular, Le] if "terms" in self.aovs else []
        if "ka" in self.aovs:
            channels.append(ka)
        if self.ambient_occlusion:
            channels.append(mi.Color3f(ao))
        channels += per_light
        if "moments" in self.aovs:
            channels.append(self._square(L, valid))
        if "shadowed" in self.passes:
            L_shadowed = Le + shadowed["direct"]
            channels.append(L_shadowed)
            if "terms" in self.aovs:
                channels += [shadowed["diffuse"], shadowed["specular"]]
            channels += shadowed["lights"]
            if "moments" in self.aovs:
                channels.append(self._square(L_shadowed, valid))
        if "occluded" in self.passes:
            L_occluded = Le + occluded_ambient + shadowed["direct"]
            channels += [L_occluded, occluded_ambient, mi.Color3f(ao)]
        values = [value for channel in channels for value in channel]
        return L, valid, values + [mi.Float(0)] * (len(self.aov_names()) - len(values))

    def _emission_only(self, Le: mi.Color3f, valid: mi.Bool) -> list[mi.Float]:
        """The AOVs where nothing is shaded: every image (each pass's too) is Le."""
        m2 = self._square(Le, valid)
        layers = {"emission": Le, "m2": m2, "shadowed": Le, "shadowed.m2": m2, "occluded": Le}
        values = {f"{name}.{c}": layer[i] for name, layer in layers.items()
                  for i, c in enumerate("RGB")}
        return [values.get(name, mi.Float(0)) for name in self.aov_names()]

    @staticmethod
    def _square(L: mi.Color3f, valid: mi.Bool) -> mi.Color3f:
        """The per-sample second moment of the image (what the film shows: 0 if invalid)."""
        image = dr.select(valid, L, 0)
        return image * image

    # ------------------------------------------------------------------
    #  Phases
    # ------------------------------------------------------------------

    def _sample_light(self, emitter: mi.Emitter, si: mi.SurfaceInteraction3f,
                      sample: mi.Point2f, active: mi.Bool
                      ) -> tuple[mi.DirectionSample3f, mi.Color3f]:
        """E_l for one light: Mitsuba's own sample, or an area light collapsed to a point."""
        is_area = mi.has_flag(emitter.flags(), mi.EmitterFlags.Surface)
        if is_area and self.area_lights == "point":
            return _area_light_as_point(emitter, si, active)
        return emitter.sample_direction(si, sample, active)

    def _ambient_occlusion(self, scene: mi.Scene, si: mi.SurfaceInteraction3f,
                           sampler: mi.Sampler, active: mi.Bool) -> mi.Float:
        """AO(x): the fraction of cosine-distributed directions around the shading normal,
        on the side the viewer sees, whose ray meets nothing within ao_distance."""
        unoccluded = mi.Float(0)
        reach = _kernel_input(self.ao_reach)
        for _ in range(self.ao_samples):
            d = mi.warp.square_to_cosine_hemisphere(sampler.next_2d())
            d.z = dr.mulsign(d.z, mi.Frame3f.cos_theta(si.wi))
            ray = si.spawn_ray(si.to_world(d))
            ray.maxt = reach
            unoccluded += dr.select(scene.ray_test(ray, active), 0.0, 1.0)
        return unoccluded / self.ao_samples

    def _physical_terms(self, bsdf: mi.BSDFPtr, si: mi.SurfaceInteraction3f,
                        wo: mi.Vector3f, E_l: mi.Color3f, active: mi.Bool
                        ) -> tuple[mi.Color3f, mi.Color3f, mi.Color3f]:
        """f_r(l, v) max(0, n.l) E_l: (diffuse component, the rest, the whole)."""
        f_cos = bsdf.eval(mi.BSDFContext(), si, wo, active)
        ctx_diffuse = mi.BSDFContext()
        ctx_diffuse.type_mask = +mi.BSDFFlags.Diffuse
        f_cos_diffuse = bsdf.eval(ctx_diffuse, si, wo, active)
        # The whole is f_cos * E_l, computed exactly as `path` does: they agree bitwise.
        direct_l = f_cos * E_l
        diffuse_l = f_cos_diffuse * E_l
        return diffuse_l, direct_l - diffuse_l, direct_l

    def _classic_terms(self, index: int, emitter: mi.Emitter, bsdf: mi.BSDFPtr,
                       si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                       ds: mi.DirectionSample3f, E_l: mi.Color3f, active: mi.Bool
                       ) -> tuple[mi.Color3f, mi.Color3f, mi.Color3f]:
        """a_l(d)/pi [kd max(0,n.l) Id_l + ks max(0,r.v)^alpha Is_l]."""
        # aI_l = a_l(d) I_l: E_l carries 1/d^2, which a_l(d) replaces (none at infinity).
        if mi.has_flag(emitter.flags(), mi.EmitterFlags.Infinite):
            aI_l = E_l
        else:
            d2 = ds.dist * ds.dist
            kc, kl, kq = (_kernel_input(k) for k in (self.kc, self.kl, self.kq))
            aI_l = E_l * (d2 / (kc + kl * ds.dist + kq * d2))
        Id_l = aI_l * self._override_scale("Id_", index, emitter)
        Is_l = aI_l * self._override_scale("Is_", index, emitter)
        kd_cos, ks_spec = _dispatch(bsdf, _classic_reflectance, si, wo, active)
        diffuse_l = kd_cos * Id_l * dr.inv_pi
        specular_l = ks_spec * Is_l * dr.inv_pi
        return diffuse_l, specular_l, diffuse_l + specular_l

    def _override_scale(self, prefix: str, index: int, emitter: mi.Emitter) -> mi.Color3f:
        """Id_l / I_l: scales the light's own intensity to the override, keeping falloff."""
        override = self.override_lights.get(prefix, {}).get(index)
        if override is None:
            return mi.Color3f(1)
        own = _emitter_intensity(emitter)
        return _kernel_input([o / c if c > 0 else 0.0 for o, c in zip(override, own)])

    def to_string(self) -> str:
        return (f"LocalPhongIntegrator[form={self.form}, shadows={self.shadows}, "
                f"ambient={self.Ia}, area_lights={self.area_lights}]")


# ----------------------------------------------------------------------
#  Per-material look-ups, dispatched over the BSDFs a ray can hit
# ----------------------------------------------------------------------

def _dispatch(bsdf: mi.BSDFPtr | mi.BSDF, function, *args):  # noqa: ANN001, ANN202
    """Call ``function(bsdf_instance, *args)`` for every BSDF a lane hit (one kernel);
    in scalar variants ``bsdf`` is that one instance already."""
    if isinstance(bsdf, mi.BSDF):
        return function(bsdf, *args)
    return dr.dispatch(bsdf, function, *args)


def _ambient_reflectance(bsdf: mi.BSDF, si: mi.SurfaceInteraction3f,
                         active: mi.Bool) -> mi.Color3f:
    """k_a: a phong BSDF's ambient reflectance (inside a wrapper too), else the diffuse
    reflectance."""
    with local_query("ambient"):
        return bsdf.eval_diffuse_reflectance(si, active)


def _diffuse_reflectance(bsdf: mi.BSDF, si: mi.SurfaceInteraction3f,
                         active: mi.Bool) -> mi.Color3f:
    return bsdf.eval_diffuse_reflectance(si, active)


def _classic_reflectance(bsdf: mi.BSDF, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                         active: mi.Bool) -> tuple[mi.Color3f, mi.Color3f]:
    """(kd max(0, n.l), ks max(0, r.v)^alpha); no highlight for BSDFs without a phong.

    A wrapper that holds phong BSDFs is asked through its own ``eval`` (a ``classic``
    query): it perturbs the normal, blends or masks the slides' terms as it would f_r cos.
    Other BSDFs inside such a wrapper contribute their f_r cos (times pi: kd max(0, n.l)
    for a diffuse one).
    """
    if isinstance(bsdf, PhongBSDF):
        return bsdf.classic_terms(si, wo, active)
    with local_query("classic") as query:
        kd_cos = bsdf.eval(_components(mi.BSDFFlags.Diffuse), si, wo, active)
        ks_spec = bsdf.eval(_components(mi.BSDFFlags.Glossy), si, wo, active)
    if query.answered:
        return kd_cos * dr.pi, ks_spec * dr.pi
    cos_o = mi.Frame3f.cos_theta(wo)
    front = active & (mi.Frame3f.cos_theta(si.wi) > 0) & (cos_o > 0)
    kd_cos = bsdf.eval_diffuse_reflectance(si, front) * cos_o
    return dr.select(front, kd_cos, 0), mi.Color3f(0)


def _components(flags: mi.BSDFFlags) -> mi.BSDFContext:
    ctx = mi.BSDFContext()
    ctx.type_mask = +flags
    return ctx


# ----------------------------------------------------------------------
#  Lights
# ----------------------------------------------------------------------

def _emitter_intensity(emitter: mi.Emitter) -> list[float]:
    """The emitter's own intensity (point, spot), irradiance (directional) or radiance."""
    params = mi.traverse(emitter)
    for key in ("intensity.value", "irradiance.value", "radiance.value"):
        if key in params:
            return rgb_values(params[key])
    raise ValueError(f"local_phong: cannot override the intensity of emitter "
                     f"'{emitter.id()}' (a textured or environment light)")


def _area_light_as_point(emitter: mi.Emitter, si: mi.SurfaceInteraction3f,
                         active: mi.Bool) -> tuple[mi.DirectionSample3f, mi.Color3f]:
    """A planar area light as a point light at its centre: I = L_e A cos(theta_e)."""
    shape = emitter.get_shape()
    area = dr.slice(shape.surface_area())
    centre = mi.Point3f(shape.bbox().center())
    at_centre = shape.sample_position(0.0, mi.Point2f(0.5, 0.5))
    n_e = at_centre.n
    # Radiance leaving the centre along its normal.
    si_e = dr.zeros(mi.SurfaceInteraction3f)
    si_e.p, si_e.n, si_e.uv = centre, n_e, at_centre.uv
    si_e.sh_frame = mi.Frame3f(n_e)
    si_e.wi = mi.Vector3f(0, 0, 1)
    L_e = emitter.eval(si_e)

    to_light = centre - si.p
    dist = dr.norm(to_light)
    ds = dr.zeros(mi.DirectionSample3f)
    ds.p, ds.n, ds.d, ds.dist = centre, n_e, to_light / dist, dist
    ds.pdf, ds.delta = 1.0, True
    cos_e = dr.maximum(dr.dot(n_e, -ds.d), 0)
    E_l = dr.select(active, L_e * (area * cos_e) / (dist * dist), 0)
    return ds, E_l


# ----------------------------------------------------------------------
#  Property helpers
# ----------------------------------------------------------------------

def _kernel_input(value: float | list[float]) -> mi.Float | mi.Color3f:
    """A setting (a float, or rgb as a list) that the kernel reads from memory instead of
    holding it as a literal: a new value (the next point of an ambient sweep, a teacher's
    next try) then reuses the compiled kernel instead of compiling another, 0.2-0.3 s
    each (measured). Mitsuba makes its textures' values opaque for the same reason."""
    if isinstance(value, list):
        return dr.opaque(mi.Color3f, value)
    return dr.opaque(mi.Float, value)


def _color(value: object, name: str) -> list[float]:
    if isinstance(value, mi.Texture):  # an <rgb> given through load_dict
        value = value.eval(dr.zeros(mi.SurfaceInteraction3f))
        value = rgb_values(value)
    try:
        values = [float(v) for v in value] if hasattr(value, "__len__") else [float(value)] * 3
    except (TypeError, ValueError):
        _reject(f"{name} must be an rgb value or a float, got {value!r}")
    if len(values) != 3 or any(not math.isfinite(v) or v < 0 for v in values):
        _reject(f"{name} must be three finite values >= 0, got {values}")
    return values


def _rgb(values: list[float]) -> dict:
    return {"type": "rgb", "value": list(values)}


def _reject(problem: str) -> None:
    raise ValueError(f"local_phong integrator: {problem}")


def register() -> None:
    mi.register_integrator("local_phong", LocalPhongIntegrator)
