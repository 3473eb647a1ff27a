"""Phong stand-ins for Mitsuba's BSDFs (``--materials phong``).

Replacing every BSDF of a scene by a ``phong`` BSDF, for the local *and* the
global renders, makes the comparison isolate what the local model leaves out
(shadows, interreflection) from what Phong cannot represent. The mapping works
on the scene's XML before Mitsuba loads it, ``<include>``d files included (they are
read, converted and put in place of their ``<include>``):

============================  ==========================================================
Mitsuba BSDF                  phong stand-in
============================  ==========================================================
diffuse                       kd = reflectance, ks = 0
plastic, roughplastic         kd = diffuse_reflectance (scaled by 1 - F0 if constant),
                              ks = F0 * specular_reflectance with
                              F0 = ((int_ior/ext_ior - 1) / (int_ior/ext_ior + 1))^2,
                              exponent from the roughness
conductor, roughconductor     kd = 0, ks = the BSDF's own reflectance at normal incidence
                              (Mitsuba evaluates it: the Fresnel term of its eta, k),
                              exponent from the roughness
twosided (one BSDF inside)    the stand-in of the BSDF inside, with twosided=true (when
                              that is a phong; else the wrapper, around its stand-in)
twosided (two), bumpmap,      the wrapper itself, around the stand-ins of the BSDFs it
normalmap, mask, blendbsdf    wraps (a normal-mapped plastic: a normal-mapped phong)
phong, null                   itself
(shape without a BSDF)        kd = 0.5, ks = 0 (Mitsuba's implicit diffuse)
anything else                 itself, in both renders (dielectrics, hair, polarizers,
                              measured data, ...): listed in ``Conversion.kept`` with why,
                              and one warning line for the scene
============================  ==========================================================

Roughness alpha (Beckmann/GGX ``alpha``; smooth BSDFs count as alpha = 0.01)
becomes the Phong exponent 2/alpha^2 - 2 (Walter et al. 2007), clamped to [1, 10000].
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from .errors import PhongkitError, PhongkitWarning

MATERIAL_MODES = ("original", "phong")
SMOOTH_ALPHA = 0.01
DEFAULT_ROUGH_ALPHA = 0.1
MAX_EXPONENT = 10000.0
DEFAULT_INT_IOR, DEFAULT_EXT_IOR = 1.49, 1.000277
#: Named IORs Mitsuba accepts for int_ior/ext_ior that scenes commonly use.
NAMED_IOR = {"vacuum": 1.0, "air": 1.000277, "water": 1.333, "bk7": 1.5046,
             "polypropylene": 1.49, "acrylic glass": 1.49, "diamond": 2.419}
#: BSDFs that wrap others: they stay, around the stand-ins of what they wrap.
WRAPPERS = ("twosided", "bumpmap", "normalmap", "mask", "blendbsdf")
#: BSDFs that are their own stand-in.
UNCHANGED = ("phong", "null")
#: Why a BSDF without a stand-in has none (others: "no Phong stand-in is defined for it").
NO_STAND_IN = {
    "dielectric": "it refracts (delta transmission); Phong only reflects",
    "roughdielectric": "it refracts (rough transmission); Phong only reflects",
    "thindielectric": "it transmits (a thin sheet); Phong only reflects",
    "pplastic": "it polarizes what it reflects; phong is unpolarized",
    "polarizer": "it is a polarizing filter; Phong only reflects",
    "hair": "it scatters around a fibre, not off a surface",
    "measured": "it is measured data (a tabulated BRDF), with no kd, ks or roughness",
    "measured_polarized": "it is measured polarized data, with no kd, ks or roughness",
    "principled": "its sheen, clearcoat and transmission have no Phong terms",
    "principledthin": "its sheen and transmission have no Phong terms",
}
#: Nested includes deeper than this are a cycle.
MAX_INCLUDE_DEPTH = 16


def exponent_from_roughness(alpha: float) -> float:
    """Phong exponent equivalent to a microfacet roughness: 2/alpha^2 - 2, clamped."""
    return float(min(max(2.0 / (alpha * alpha) - 2.0, 1.0), MAX_EXPONENT))


@dataclass
class Conversion:
    """What :func:`replace_materials` did: the BSDFs it kept as they are (``{"id", "type",
    "why"}`` each) and the included files it read and inlined."""

    kept: list[dict[str, str | None]] = field(default_factory=list)
    included: list[Path] = field(default_factory=list)


def replace_materials(root: ET.Element, scene_name: str,
                      params: dict[str, str] | None = None) -> Conversion:
    """Replace every BSDF element under ``root`` by its phong stand-in, in place.

    ``<include>``s are inlined first (their file names resolved through Mitsuba's file
    resolver, ``$name`` from ``params`` and the file's ``<default>``s), so that their BSDFs
    are converted too. BSDFs without a stand-in stay, and one warning line names them.
    """
    conversion = Conversion()
    values = {d.get("name"): d.get("value", "") for d in root.iter("default")}
    values.update(params or {})
    _inline_includes(root, values, conversion, depth=0)
    _convert_children(root, conversion)
    if conversion.kept:
        listed = ", ".join((f"'{k['id']}' ({k['type']})" if k["id"] else str(k["type"]))
                           for k in conversion.kept)
        warnings.warn(f"--materials phong: {scene_name} keeps {len(conversion.kept)} "
                      f"BSDF{'s' if len(conversion.kept) > 1 else ''} without a Phong "
                      f"stand-in as {'they are' if len(conversion.kept) > 1 else 'it is'}, "
                      f"in both renders: {listed} (metrics.json: materials.kept)",
                      PhongkitWarning, stacklevel=2)
    return conversion


# ----------------------------------------------------------------------
#  Includes
# ----------------------------------------------------------------------

def _inline_includes(element: ET.Element, values: dict[str, str], conversion: Conversion,
                     depth: int) -> None:
    """Put each ``<include>``'s scene children in its place (recursively). An include that
    cannot be found is left for Mitsuba's loader to report."""
    import mitsuba as mi

    for index, child in reversed(list(enumerate(element))):
        if child.tag != "include":
            _inline_includes(child, values, conversion, depth)
            continue
        if depth >= MAX_INCLUDE_DEPTH:
            raise PhongkitError(f"--materials phong: includes nested deeper than "
                                f"{MAX_INCLUDE_DEPTH} (a cycle?) at {child.get('filename')}")
        name = re.sub(r"\$(\w+)", lambda m: values.get(m.group(1), m.group(0)),
                      child.get("filename", ""))
        path = Path(str(mi.file_resolver().resolve(name)))
        if not path.is_file():
            continue
        try:
            included = ET.fromstring(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ET.ParseError) as e:
            raise PhongkitError(f"--materials phong: cannot read included file {path}: "
                                f"{e}") from None
        if _major(included) < 3 <= _major(element):
            # Inlined, it would skip the upgrade Mitsuba applies to an older file.
            raise PhongkitError(f"--materials phong: included file {path.name} is a Mitsuba "
                                f"{included.get('version')} file inside a 3.x scene, which "
                                "phongkit cannot convert; upgrade it to version 3 or use "
                                "--materials original")
        conversion.included.append(path)
        _inline_includes(included, values, conversion, depth + 1)
        parts = list(included) if included.tag == "scene" else [included]
        element[index:index + 1] = parts


def _major(element: ET.Element) -> int:
    """The major Mitsuba version a ``<scene>`` declares (3 when it declares none)."""
    try:
        return int(str(element.get("version", "3")).split(".")[0])
    except ValueError:
        return 3


# ----------------------------------------------------------------------
#  BSDFs
# ----------------------------------------------------------------------

#: Shapes that take no BSDF of their own: a shapegroup holds shapes (which get theirs), an
#: instance refers to a shapegroup (Mitsuba refuses a BSDF in either).
SHAPES_WITHOUT_BSDF = ("shapegroup", "instance")


def _convert_children(element: ET.Element, conversion: Conversion) -> None:
    """Replace the BSDFs below ``element``; shapes without one get Mitsuba's implicit
    diffuse as a phong."""
    for index, child in enumerate(list(element)):
        if child.tag == "bsdf":
            element[index] = _stand_in(child, conversion)
        else:
            _convert_children(child, conversion)
    if (element.tag == "shape" and element.get("type") not in SHAPES_WITHOUT_BSDF
            and not any(c.tag in ("bsdf", "ref") for c in element)):
        element.append(_phong(None, {"diffuse_reflectance": _float(0.5),
                                     "specular_reflectance": _float(0.0)}))


def _stand_in(bsdf: ET.Element, conversion: Conversion) -> ET.Element:
    kind = bsdf.get("type", "")
    if kind in UNCHANGED:
        return bsdf
    if kind in WRAPPERS:
        return _wrapper(bsdf, conversion)
    if kind == "diffuse":
        return _phong(bsdf, {"diffuse_reflectance": _renamed(bsdf, "reflectance",
                                                            "diffuse_reflectance", 0.5),
                             "specular_reflectance": _float(0.0)})
    if kind in ("plastic", "roughplastic"):
        f0 = _fresnel_f0(bsdf)
        ks_scale = _float_value(bsdf, "specular_reflectance", 1.0)
        kd = _renamed(bsdf, "diffuse_reflectance", "diffuse_reflectance", 0.5)
        _scale_constant(kd, 1.0 - f0)
        alpha = SMOOTH_ALPHA if kind == "plastic" else _float_value(bsdf, "alpha",
                                                                    DEFAULT_ROUGH_ALPHA)
        return _phong(bsdf, {"diffuse_reflectance": kd,
                             "specular_reflectance": _float(min(f0 * ks_scale, 1.0)),
                             "exponent": _float(exponent_from_roughness(alpha))})
    if kind in ("conductor", "roughconductor"):
        alpha = SMOOTH_ALPHA if kind == "conductor" else _float_value(bsdf, "alpha",
                                                                      DEFAULT_ROUGH_ALPHA)
        ks = _normal_incidence_reflectance(bsdf)
        return _phong(bsdf, {"diffuse_reflectance": _float(0.0),
                             "specular_reflectance": ET.Element(
                                 "rgb", {"value": ", ".join(f"{v:.6g}" for v in ks)}),
                             "exponent": _float(exponent_from_roughness(alpha))})
    conversion.kept.append({"id": bsdf.get("id"), "type": kind,
                            "why": NO_STAND_IN.get(kind, "no Phong stand-in is defined "
                                                         "for it")})
    return bsdf


def _wrapper(bsdf: ET.Element, conversion: Conversion) -> ET.Element:
    """A wrapper around the stand-ins of what it wraps; a twosided around one BSDF whose
    stand-in is a phong becomes that phong with twosided=true (the classic form's
    highlight then needs no wrapper)."""
    inner = [_stand_in(c, conversion) if c.tag == "bsdf" else c for c in bsdf]
    nested = [c for c in inner if c.tag in ("bsdf", "ref")]
    if (bsdf.get("type") == "twosided" and len(nested) == 1
            and nested[0].get("type") == "phong"):
        phong = nested[0]
        for old in [c for c in phong if c.get("name") == "twosided"]:
            phong.remove(old)
        if bsdf.get("id"):
            phong.set("id", bsdf.get("id"))
        phong.append(ET.Element("boolean", {"name": "twosided", "value": "true"}))
        return phong
    wrapper = ET.Element("bsdf", dict(bsdf.attrib))
    wrapper.extend(inner)
    return wrapper


def _phong(original: ET.Element | None, values: dict[str, ET.Element]) -> ET.Element:
    element = ET.Element("bsdf", {"type": "phong"})
    if original is not None and original.get("id"):
        element.set("id", original.get("id"))
    for name, value in values.items():
        value.set("name", name)
        element.append(value)
    return element


def _float(value: float) -> ET.Element:
    return ET.Element("float", {"value": f"{value:.6g}"})


def _child(bsdf: ET.Element, name: str) -> ET.Element | None:
    return next((c for c in bsdf if c.get("name") == name), None)


def _renamed(bsdf: ET.Element, name: str, new_name: str, default: float) -> ET.Element:
    """A copy of the BSDF's property (value or nested texture) under a new name."""
    found = _child(bsdf, name)
    if found is None:
        return _float(default)
    copy = ET.fromstring(ET.tostring(found))
    copy.set("name", new_name)
    return copy


def _float_value(bsdf: ET.Element, name: str, default: float) -> float:
    found = _child(bsdf, name)
    if found is None:
        return default
    try:
        return float(found.get("value", default))
    except ValueError:
        return default


def _ior(bsdf: ET.Element, name: str, default: float) -> float:
    found = _child(bsdf, name)
    if found is None:
        return default
    value = found.get("value", "")
    try:
        return float(value)
    except ValueError:
        return NAMED_IOR.get(value.lower(), default)


def _fresnel_f0(bsdf: ET.Element) -> float:
    eta = _ior(bsdf, "int_ior", DEFAULT_INT_IOR) / _ior(bsdf, "ext_ior", DEFAULT_EXT_IOR)
    return ((eta - 1) / (eta + 1)) ** 2


def _scale_constant(element: ET.Element, factor: float) -> None:
    """Scale a constant rgb/float value in place; textures are left as they are."""
    if element.tag not in ("rgb", "float") or "value" not in element.attrib:
        return
    try:
        values = [float(v) for v in element.get("value").replace(",", " ").split()]
    except ValueError:
        return
    element.set("value", ", ".join(f"{v * factor:.6g}" for v in values))


def _normal_incidence_reflectance(bsdf: ET.Element) -> list[float]:
    """Mitsuba's own conductor, sampled at normal incidence: its reflectance per channel."""
    import drjit as dr
    import mitsuba as mi

    xml = ET.tostring(bsdf, encoding="unicode")
    try:
        plugin = mi.load_string(xml.replace("<bsdf", '<bsdf version="3.0.0"', 1))
    except Exception as e:  # noqa: BLE001 - Mitsuba's own message says what is wrong
        raise PhongkitError(f"--materials phong: cannot read {bsdf.get('type')} BSDF "
                            f"'{bsdf.get('id') or ''}': {str(e).splitlines()[0]}") from None
    n = 4096
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(0, 0, 1)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, n)
    _, weight = plugin.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d())
    return [min(float(dr.mean(weight[i])[0]), 1.0) for i in range(3)]
