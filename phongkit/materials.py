"""Phong stand-ins for Mitsuba's BSDFs (``--materials phong``).

Replacing every BSDF of a scene by a ``phong`` BSDF, for the local *and* the
global renders, makes the comparison isolate what the local model leaves out
(shadows, interreflection) from what Phong cannot represent. The mapping works
on the scene's XML before Mitsuba loads it:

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
twosided                      the stand-in of the BSDF inside, with twosided=true
(shape without a BSDF)        kd = 0.5, ks = 0 (Mitsuba's implicit diffuse)
anything else                 an error naming the BSDF: it has no sensible stand-in
============================  ==========================================================

Roughness alpha (Beckmann/GGX ``alpha``; smooth BSDFs count as alpha = 0.01)
becomes the Phong exponent 2/alpha^2 - 2 (Walter et al. 2007), clamped to [1, 10000].
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .errors import PhongkitError

MATERIAL_MODES = ("original", "phong")
SMOOTH_ALPHA = 0.01
DEFAULT_ROUGH_ALPHA = 0.1
MAX_EXPONENT = 10000.0
DEFAULT_INT_IOR, DEFAULT_EXT_IOR = 1.49, 1.000277
#: Named IORs Mitsuba accepts for int_ior/ext_ior that scenes commonly use.
NAMED_IOR = {"vacuum": 1.0, "air": 1.000277, "water": 1.333, "bk7": 1.5046,
             "polypropylene": 1.49, "acrylic glass": 1.49, "diamond": 2.419}


def exponent_from_roughness(alpha: float) -> float:
    """Phong exponent equivalent to a microfacet roughness: 2/alpha^2 - 2, clamped."""
    return float(min(max(2.0 / (alpha * alpha) - 2.0, 1.0), MAX_EXPONENT))


def replace_materials(root: ET.Element, scene_name: str) -> None:
    """Replace every BSDF element under ``root`` by its phong stand-in, in place."""
    for parent in root.iter():
        for index, child in enumerate(list(parent)):
            if child.tag == "bsdf":
                parent[index] = _stand_in(child, scene_name)
        if parent.tag == "shape" and not any(c.tag in ("bsdf", "ref") for c in parent):
            parent.append(_phong(None, {"diffuse_reflectance": _float(0.5),
                                        "specular_reflectance": _float(0.0)}))


def _stand_in(bsdf: ET.Element, scene_name: str) -> ET.Element:
    kind = bsdf.get("type", "")
    if kind == "phong":
        return bsdf
    if kind == "twosided":
        inner = [c for c in bsdf if c.tag == "bsdf"]
        if len(inner) != 1:
            _unmappable(bsdf, scene_name, "a twosided BSDF with two different sides")
        mapped = _stand_in(inner[0], scene_name)
        if bsdf.get("id"):
            mapped.set("id", bsdf.get("id"))
        mapped.append(ET.Element("boolean", {"name": "twosided", "value": "true"}))
        return mapped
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
        ks = _normal_incidence_reflectance(bsdf, scene_name)
        return _phong(bsdf, {"diffuse_reflectance": _float(0.0),
                             "specular_reflectance": ET.Element(
                                 "rgb", {"value": ", ".join(f"{v:.6g}" for v in ks)}),
                             "exponent": _float(exponent_from_roughness(alpha))})
    _unmappable(bsdf, scene_name, f"a {kind} BSDF")
    raise AssertionError  # unreachable


def _unmappable(bsdf: ET.Element, scene_name: str, what: str) -> None:
    name = f" '{bsdf.get('id')}'" if bsdf.get("id") else ""
    raise PhongkitError(f"--materials phong: BSDF{name} in {scene_name} is {what}, which has "
                        "no Phong stand-in; use --materials original or change that material")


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


def _normal_incidence_reflectance(bsdf: ET.Element, scene_name: str) -> list[float]:
    """Mitsuba's own conductor, sampled at normal incidence: its reflectance per channel."""
    import drjit as dr
    import mitsuba as mi

    xml = ET.tostring(bsdf, encoding="unicode")
    try:
        plugin = mi.load_string(xml.replace("<bsdf", '<bsdf version="3.0.0"', 1))
    except Exception as e:  # noqa: BLE001 - Mitsuba's own message says what is wrong
        raise PhongkitError(f"--materials phong: cannot read {bsdf.get('type')} BSDF in "
                            f"{scene_name}: {str(e).splitlines()[0]}") from None
    n = 4096
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(0, 0, 1)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, n)
    _, weight = plugin.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d())
    return [min(float(dr.mean(weight[i])[0]), 1.0) for i in range(3)]
