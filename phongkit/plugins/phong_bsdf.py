"""The ``phong`` BSDF: the modified, energy-normalised Phong model."""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Iterator

import drjit as dr
import mitsuba as mi

from . import SPECULAR_LOBES, blinn_lobe_max_albedo, rgb_values

# ----------------------------------------------------------------------
#  What the local integrator asks of a phong BSDF inside a wrapper
# ----------------------------------------------------------------------

class LocalQuery:
    r"""A question of the ``local_phong`` integrator, put to the phong BSDFs that Mitsuba's
    wrappers (twosided, normalmap, bumpmap, mask, blendbsdf) hold: those pass on only
    ``eval`` and ``eval_diffuse_reflectance``. While a query is open (in this thread:
    Dr.Jit traces the calls where they are made), phong answers

    * ``classic``: ``eval`` returns the slides' terms in the units of ``f_r cos``,
      :math:`(k_d \max(0, n.l) + k_s \max(0, r.v)^\alpha) / \pi`, diffuse and specular
      parts selected by the context's component mask as for the physical model;
    * ``ambient``: ``eval_diffuse_reflectance`` returns :math:`k_a`;

    and sets ``answered``, so the integrator knows a phong was reached.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.answered = False


_OPEN = threading.local()


@contextlib.contextmanager
def local_query(kind: str) -> Iterator[LocalQuery]:
    """Open a :class:`LocalQuery` (``classic`` or ``ambient``) for the calls in the block."""
    query, outer = LocalQuery(kind), getattr(_OPEN, "query", None)
    _OPEN.query = query
    try:
        yield query
    finally:
        _OPEN.query = outer


def _asked(kind: str) -> bool:
    query = getattr(_OPEN, "query", None)
    if query is None or query.kind != kind:
        return False
    query.answered = True
    return True


class PhongBSDF(mi.BSDF):
    r"""
    .. _bsdf-phong:

    Modified Phong BSDF (:monosp:`phong`)
    -------------------------------------

    .. pluginparameters::

     * - diffuse_reflectance
       - |spectrum| or |texture|
       - Diffuse reflectance :math:`k_d`. (Default: 0.5)
     * - specular_reflectance
       - |spectrum| or |texture|
       - Specular reflectance :math:`k_s`. (Default: 0.2)
     * - exponent
       - |float|
       - Shininess :math:`\alpha > 0`: 5-10 looks like plastic, 100-200 like metal. (Default: 30)
     * - ambient_reflectance
       - |spectrum| or |texture|
       - Ambient reflectance :math:`k_a`, used only by the ``local_phong`` integrator's
         ambient term :math:`k_a I_a`. (Default: :math:`k_d`)
     * - lobe
       - |string|
       - ``phong`` (mirror direction :math:`r`) or ``blinn`` (half vector :math:`h`).
         (Default: ``phong``)
     * - twosided
       - |bool|
       - Reflect on both sides of the surface, like Mitsuba's ``twosided`` wrapper, but
         visible to the local integrator's ``classic`` form. (Default: |false|)

    The energy-normalised, reciprocal modified Phong model of Lafortune & Willems
    (1994), with l the direction to the light, v the direction to the viewer,
    r = 2 (n.v) n - v (mirror of v; by symmetry r.l equals the slides' r.v) and
    h = normalize(l + v):

    .. math::

        f_r = k_d / \pi + k_s (\alpha+2)/(2\pi) \max(0, r \cdot l)^\alpha      \text{(phong)}

        f_r = k_d / \pi + k_s (\alpha+8)/(8\pi) \max(0, n \cdot h)^\alpha      \text{(blinn)}

    ``eval`` returns :math:`f_r \cos\theta_o`, as every Mitsuba BSDF does. One-sided
    unless ``twosided`` is set.

    Energy: constant values with :math:`k_d + k_s > 1` in any channel are rejected at load
    time. For the ``blinn`` lobe the bound uses the lobe's true maximum albedo
    (:py:func:`blinn_lobe_max_albedo`, up to 1.075), because its normalisation is only an
    approximation. Negative or NaN values and :math:`\alpha \le 0` are rejected too.

    Sampling picks the diffuse lobe (cosine-weighted) or the specular lobe (a cosine power
    around r, or around n for h) in proportion to the mean of :math:`k_d` and :math:`k_s` at
    the shading point; the pdf is the matching mixture.

    .. tabs::

        .. code-tab:: xml

            <bsdf type="phong">
                <rgb name="diffuse_reflectance" value="0.6, 0.1, 0.1"/>
                <rgb name="specular_reflectance" value="0.3"/>
                <float name="exponent" value="50"/>
            </bsdf>
    """

    def __init__(self, props: mi.Properties) -> None:
        super().__init__(props)
        name = props.id() or "phong"
        for key in ("diffuse_reflectance", "specular_reflectance", "ambient_reflectance"):
            if key in props:
                _check_raw_value(name, key, props.get(key))
        self.kd = props.get_texture("diffuse_reflectance", 0.5)
        self.ks = props.get_texture("specular_reflectance", 0.2)
        self.ka = (props.get_texture("ambient_reflectance")
                   if "ambient_reflectance" in props else self.kd)
        self.alpha = float(props.get("exponent", 30.0))
        self.lobe = str(props.get("lobe", "phong"))
        self.twosided = bool(props.get("twosided", False))

        if not (self.alpha > 0 and math.isfinite(self.alpha)):
            _reject(name, f"exponent must be a finite number > 0, got {self.alpha}",
                    "set <float name=\"exponent\" value=\"30\"/>")
        if self.lobe not in SPECULAR_LOBES:
            _reject(name, f"lobe must be one of {', '.join(SPECULAR_LOBES)}, got {self.lobe!r}",
                    "use lobe=\"phong\" or lobe=\"blinn\"")
        self._check_energy(name)

        sides = mi.BSDFFlags.FrontSide | (mi.BSDFFlags.BackSide if self.twosided else 0)
        diffuse = mi.BSDFFlags.DiffuseReflection | sides
        glossy = mi.BSDFFlags.GlossyReflection | sides
        self.m_components = [diffuse, glossy]
        self.m_flags = diffuse | glossy

    # ------------------------------------------------------------------
    #  Load-time validation
    # ------------------------------------------------------------------

    def _check_energy(self, name: str) -> None:
        kd, ks = _max_value(self.kd), _max_value(self.ks)
        if kd is None or ks is None:
            return
        lobe_albedo = blinn_lobe_max_albedo(self.alpha) if self.lobe == "blinn" else 1.0
        total = [d + max(1.0, lobe_albedo) * s for d, s in zip(kd, ks)]
        if max(total) > 1.0 + 1e-6:
            _reject(name, "diffuse_reflectance + specular_reflectance exceeds 1 "
                    f"(kd={_fmt(kd)}, ks={_fmt(ks)}, lobe {self.lobe} albedo "
                    f"{max(1.0, lobe_albedo):.3f}): the material would create energy",
                    "lower kd or ks so that kd + ks <= 1 in every channel")

    # ------------------------------------------------------------------
    #  The model
    # ------------------------------------------------------------------

    def specular_lobe(self, wi: mi.Vector3f, wo: mi.Vector3f) -> mi.Float:
        """The normalised specular lobe (without ks): (alpha+2)/(2 pi) max(0, r.wo)^alpha
        for ``phong``, (alpha+8)/(8 pi) max(0, n.h)^alpha for ``blinn``."""
        alpha = self.alpha
        if self.lobe == "blinn":
            h = dr.normalize(wi + wo)
            return (alpha + 8) / (8 * dr.pi) * dr.power(dr.maximum(h.z, 0), alpha)
        r = mi.reflect(wi)
        return (alpha + 2) / (2 * dr.pi) * dr.power(dr.maximum(dr.dot(r, wo), 0), alpha)

    def classic_specular(self, wi: mi.Vector3f, wo: mi.Vector3f) -> mi.Float:
        """The slides' unnormalised highlight max(0, r.v)^alpha (or max(0, n.h)^alpha)."""
        if self.lobe == "blinn":
            return dr.power(dr.maximum(dr.normalize(wi + wo).z, 0), self.alpha)
        return dr.power(dr.maximum(dr.dot(mi.reflect(wi), wo), 0), self.alpha)

    def to_front(self, wi: mi.Vector3f, wo: mi.Vector3f) -> tuple[mi.Vector3f, mi.Vector3f]:
        """Mirror both directions to the front side when a two-sided surface is seen from
        behind; a one-sided surface keeps them (and reflects nothing from behind)."""
        if not self.twosided:
            return wi, wo
        side = dr.select(wi.z < 0, -1.0, 1.0)
        return mi.Vector3f(wi.x, wi.y, wi.z * side), mi.Vector3f(wo.x, wo.y, wo.z * side)

    def classic_terms(self, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                      active: mi.Bool) -> tuple[mi.Color3f, mi.Color3f]:
        """The slides' (kd max(0, n.l), ks max(0, r.v)^alpha), for the local integrator."""
        wi, wo = self.to_front(si.wi, wo)
        front = active & (mi.Frame3f.cos_theta(wi) > 0) & (mi.Frame3f.cos_theta(wo) > 0)
        kd_cos = self.kd.eval(si, front) * mi.Frame3f.cos_theta(wo)
        ks_spec = self.ks.eval(si, front) * self.classic_specular(wi, wo)
        return dr.select(front, kd_cos, 0), dr.select(front, ks_spec, 0)

    def _lobe_weights(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f,
                      active: mi.Bool) -> tuple[mi.Float, mi.Float]:
        """Probability of sampling each lobe: proportional to mean(kd) and mean(ks)."""
        has_diffuse = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0)
        has_specular = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1)
        w_d = dr.mean(self.kd.eval(si, active)) if has_diffuse else mi.Float(0)
        w_s = dr.mean(self.ks.eval(si, active)) if has_specular else mi.Float(0)
        total = w_d + w_s
        p_s = dr.select(total > 0, w_s / total, 0)
        return 1 - p_s, p_s

    def _specular_pdf(self, wi: mi.Vector3f, wo: mi.Vector3f) -> mi.Float:
        """Solid-angle pdf of the specular sampling strategy."""
        alpha = self.alpha
        if self.lobe == "blinn":
            h = dr.normalize(wi + wo)
            pdf_h = (alpha + 1) / (2 * dr.pi) * dr.power(dr.maximum(h.z, 0), alpha)
            return dr.select(dr.dot(wo, h) > 0, pdf_h / (4 * dr.dot(wo, h)), 0)
        cos_r = dr.maximum(dr.dot(mi.reflect(wi), wo), 0)
        return (alpha + 1) / (2 * dr.pi) * dr.power(cos_r, alpha)

    def classic_eval(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f,
                     wo: mi.Vector3f, active: mi.Bool) -> mi.Color3f:
        """The classic terms as ``eval`` returns them under a ``classic`` query:
        (kd max(0, n.l) + ks max(0, r.v)^alpha) / pi, the parts the context enables."""
        kd_cos, ks_spec = self.classic_terms(si, wo, active)
        value = mi.Color3f(0)
        if ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0):
            value += kd_cos
        if ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1):
            value += ks_spec
        return value * dr.inv_pi

    def eval(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
             active: bool = True) -> mi.Color3f:
        if _asked("classic"):
            return self.classic_eval(ctx, si, wo, active)
        value, _ = self.eval_pdf(ctx, si, wo, active)
        return value

    def pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
            active: bool = True) -> mi.Float:
        _, pdf = self.eval_pdf(ctx, si, wo, active)
        return pdf

    def eval_pdf(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, wo: mi.Vector3f,
                 active: bool = True) -> tuple[mi.Color3f, mi.Float]:
        wi, wo = self.to_front(si.wi, wo)
        cos_i, cos_o = mi.Frame3f.cos_theta(wi), mi.Frame3f.cos_theta(wo)
        active = active & (cos_i > 0) & (cos_o > 0)

        # ---------------- f_r * cos(theta_o) -----------------
        f_r = mi.Color3f(0)
        if ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0):
            f_r += self.kd.eval(si, active) * dr.inv_pi
        if ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1):
            f_r += self.ks.eval(si, active) * self.specular_lobe(wi, wo)
        value = dr.select(active, f_r * cos_o, 0)

        # ---------------- mixture pdf -----------------
        p_d, p_s = self._lobe_weights(ctx, si, active)
        pdf = p_d * mi.warp.square_to_cosine_hemisphere_pdf(wo) + p_s * self._specular_pdf(wi, wo)
        return value, dr.select(active, pdf, 0)

    def sample(self, ctx: mi.BSDFContext, si: mi.SurfaceInteraction3f, sample1: mi.Float,
               sample2: mi.Point2f, active: bool = True) -> tuple[mi.BSDFSample3f, mi.Color3f]:
        wi, _ = self.to_front(si.wi, si.wi)
        active = active & (mi.Frame3f.cos_theta(wi) > 0)
        p_d, p_s = self._lobe_weights(ctx, si, active)
        pick_specular = sample1 < p_s

        # ---------------- draw a direction from the chosen lobe -----------------
        wo_diffuse = mi.warp.square_to_cosine_hemisphere(sample2)
        cos_t = dr.power(sample2.x, 1 / (self.alpha + 1))
        sin_t = dr.safe_sqrt(1 - cos_t * cos_t)
        sin_p, cos_p = dr.sincos(2 * dr.pi * sample2.y)
        lobe_dir = mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t)
        if self.lobe == "blinn":
            h = lobe_dir  # around n
            wo_specular = 2 * dr.dot(wi, h) * h - wi
        else:
            wo_specular = mi.Frame3f(mi.reflect(wi)).to_world(lobe_dir)
        _, wo = self.to_front(si.wi, dr.select(pick_specular, wo_specular, wo_diffuse))

        value, pdf = self.eval_pdf(ctx, si, wo, active)
        active = active & (pdf > 0)

        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        bs.pdf = pdf
        bs.eta = 1.0
        bs.sampled_component = dr.select(pick_specular, mi.UInt32(1), mi.UInt32(0))
        bs.sampled_type = dr.select(pick_specular, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                    mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
        # A purely diffuse phong (ks = 0) cancels exactly to kd, as Mitsuba's diffuse does.
        weight = dr.select(p_s == 0, self.kd.eval(si, active), value / dr.select(active, pdf, 1))
        return bs, dr.select(active, weight, 0)

    # ------------------------------------------------------------------
    #  What the rest of Mitsuba (and the local integrator) asks of a BSDF
    # ------------------------------------------------------------------

    def eval_diffuse_reflectance(self, si: mi.SurfaceInteraction3f,
                                 active: bool = True) -> mi.Color3f:
        if _asked("ambient"):
            return self.ka.eval(si, active)
        return self.kd.eval(si, active)

    def traverse(self, callback: mi.TraversalCallback) -> None:
        callback.put("diffuse_reflectance", self.kd, mi.ParamFlags.Differentiable)
        callback.put("specular_reflectance", self.ks, mi.ParamFlags.Differentiable)
        if self.ka is not self.kd:
            callback.put("ambient_reflectance", self.ka, mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys: list[str]) -> None:
        self._check_energy(self.id() or "phong")

    def to_string(self) -> str:
        return (f"PhongBSDF[lobe={self.lobe}, exponent={self.alpha}, kd={self.kd}, "
                f"ks={self.ks}]")


# ----------------------------------------------------------------------
#  Validation helpers
# ----------------------------------------------------------------------

def _reject(name: str, problem: str, fix: str) -> None:
    # Mitsuba wraps exceptions from plugin constructors; the scene loader turns
    # the "phong BSDF" prefix back into one clean line.
    raise ValueError(f"phong BSDF '{name}': {problem}; {fix}")


def _fmt(values: list[float]) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in values) + ")"


def _check_raw_value(name: str, key: str, value: object) -> None:
    """Reject NaN and negative constants before they become textures."""
    if isinstance(value, mi.Object):
        return  # a nested texture: checked through _max_value
    try:
        values = [float(v) for v in value] if hasattr(value, "__len__") else [float(value)]
    except TypeError:
        return
    if any(math.isnan(v) for v in values):
        _reject(name, f"{key} is NaN", f"give {key} a value in [0, 1]")
    if any(v < 0 for v in values):
        _reject(name, f"{key} is negative ({_fmt(values)})", f"give {key} a value in [0, 1]")


def _max_value(texture: mi.Texture) -> list[float] | None:
    """Per-channel value of a constant texture, or its maximum if it varies; None if unknown."""
    if texture.is_spatially_varying():
        try:
            return [float(texture.max())] * 3
        except Exception:  # noqa: BLE001 - not every texture knows its maximum
            return None
    si = dr.zeros(mi.SurfaceInteraction3f)
    value = texture.eval(si)
    return rgb_values(value)


def register() -> None:
    mi.register_bsdf("phong", PhongBSDF)
