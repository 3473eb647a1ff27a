"""The scene as triangles: Mitsuba's meshes as they are, analytic shapes tessellated.

Mitsuba's mesh vertex buffers (rectangles, cubes, PLY/OBJ/serialized meshes) are in world
space already. Spheres, disks and cylinders are analytic in Mitsuba; here they become the
lecture's "sphere built from many polygons": ``tessellation`` segments around, with the
exact surface normal at every vertex (smooth shading interpolates those).

The triangles are a soup (three vertices of their own each), so that every vertex can
carry its face's normal and centroid (flat shading) and its material. Every shape's
material is the ``phong`` BSDF's kd, ks, ka, alpha, lobe and sidedness, or Mitsuba's
``diffuse`` as the phong BSDF with ks = 0 (what ``--materials phong`` maps it to);
other materials are refused with the way out (``--materials phong``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PhongkitError

#: Segments around a sphere, disk or cylinder unless the caller says otherwise.
DEFAULT_TESSELLATION = 64
#: Floats per vertex, in this order (the vertex shader's inputs).
VERTEX_LAYOUT = (("in_position", 3), ("in_normal", 3), ("in_face_normal", 3),
                 ("in_centroid", 3), ("in_kd", 3), ("in_ks", 3), ("in_ka", 3),
                 ("in_Le", 3), ("in_material", 4))
VERTEX_FLOATS = sum(n for _, n in VERTEX_LAYOUT)
#: Lobe codes the shaders know.
LOBE_CODES = {"phong": 0, "blinn": 1}


@dataclass
class Material:
    kd: tuple[float, float, float]
    ks: tuple[float, float, float]
    ka: tuple[float, float, float]
    alpha: float
    lobe: int
    twosided: bool
    Le: tuple[float, float, float]  # radiance of an area light on the shape's front (else 0)


@dataclass
class Geometry:
    """Triangle soup: ``vertices`` (3 * n_triangles, VERTEX_FLOATS) float32."""

    vertices: np.ndarray
    shape_names: list[str]
    tessellated: list[bool]          # per shape: an analytic shape drawn as polygons
    n_triangles: int

    @property
    def tessellated_ids(self) -> list[int]:
        """Shape ids (1-based, as the id buffer stores them) of tessellated shapes."""
        return [i + 1 for i, t in enumerate(self.tessellated) if t]


def _rgb(texture: object, what: str, name: str) -> tuple[float, float, float]:
    import drjit as dr
    import mitsuba as mi

    from ..plugins import rgb_values

    if texture.is_spatially_varying():
        raise PhongkitError(f"-t raster: the {what} of shape {name} is a texture; the pipeline "
                            "draws constant materials only")
    return tuple(rgb_values(texture.eval(dr.zeros(mi.SurfaceInteraction3f))))


def shape_name(shape: object, index: int) -> str:
    return f"'{shape.id()}'" if shape.id() else f"#{index}"


def material_of(shape: object, index: int) -> Material:
    """The shape's Phong parameters (and its area light's radiance)."""
    import drjit as dr
    import mitsuba as mi

    from ..plugins import rgb_values

    name = shape_name(shape, index)
    bsdf = shape.bsdf()
    kind = type(bsdf).__name__
    if kind == "PhongBSDF":
        kd, ks = _rgb(bsdf.kd, "kd", name), _rgb(bsdf.ks, "ks", name)
        ka = _rgb(bsdf.ka, "ka", name)
        alpha, lobe, twosided = bsdf.alpha, LOBE_CODES[bsdf.lobe], bsdf.twosided
    elif str(bsdf).startswith("SmoothDiffuse"):
        si = dr.zeros(mi.SurfaceInteraction3f)
        kd = ka = tuple(rgb_values(bsdf.eval_diffuse_reflectance(si)))
        if "reflectance.value" not in mi.traverse(bsdf):
            raise PhongkitError(f"-t raster: the reflectance of shape {name} is a texture; "
                                "the pipeline draws constant materials only")
        ks, alpha, lobe, twosided = (0.0, 0.0, 0.0), 1.0, 0, False
    else:
        what = str(bsdf).split("[", 1)[0]
        raise PhongkitError(f"-t raster: shape {name} has a {what} BSDF, which the pipeline "
                            "does not shade; load the scene with --materials phong (materials="
                            "'phong') to draw its Phong stand-in")
    Le = (0.0, 0.0, 0.0)
    emitter = shape.emitter()
    if emitter is not None:
        params = mi.traverse(emitter)
        if "radiance.value" not in params:
            raise PhongkitError(f"-t raster: the area light on shape {name} is textured; the "
                                "pipeline draws constant area lights only")
        Le = tuple(rgb_values(params["radiance.value"]))
    return Material(kd, ks, ka, float(alpha), int(lobe), bool(twosided), Le)


# ----------------------------------------------------------------------
#  Analytic shapes -> polygons (in the shape's object space, then to_world)
# ----------------------------------------------------------------------

def _grid(n_u: int, n_v: int) -> np.ndarray:
    """Triangles (i, j, k) of a (n_u + 1) x (n_v + 1) vertex grid, two per cell."""
    u, v = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a = (u * (n_v + 1) + v).ravel()
    b, c, d = a + (n_v + 1), a + 1, a + (n_v + 1) + 1
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def tessellate_sphere(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit sphere: n segments around, n/2 rings; (positions, normals, faces)."""
    rings = max(n // 2, 2)
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, n + 1)
    t, p = np.meshgrid(phi, theta, indexing="ij")
    pos = np.stack([np.sin(p) * np.cos(t), np.sin(p) * np.sin(t), np.cos(p)], -1).reshape(-1, 3)
    faces = _grid(n, rings)
    # Cells at the poles have two vertices in one place: drop their empty triangles.
    area = np.linalg.norm(np.cross(pos[faces[:, 1]] - pos[faces[:, 0]],
                                   pos[faces[:, 2]] - pos[faces[:, 0]]), axis=1)
    return pos, pos.copy(), faces[area > 1e-12]


def tessellate_disk(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit disk in z = 0, normal +z: a fan of n triangles."""
    t = np.linspace(0, 2 * np.pi, n + 1)[:-1]
    pos = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(t), np.sin(t), 0 * t], -1)])
    faces = np.stack([np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n], 1)
    return pos, np.tile([0.0, 0.0, 1.0], (n + 1, 1)), faces


def tessellate_cylinder(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mitsuba's unit cylinder: radius 1, z from 0 to 1, no caps, normals outward."""
    t = np.linspace(0, 2 * np.pi, n + 1)
    z = np.array([0.0, 1.0])
    tt, zz = np.meshgrid(t, z, indexing="ij")
    pos = np.stack([np.cos(tt), np.sin(tt), zz], -1).reshape(-1, 3)
    normals = pos * np.array([1.0, 1.0, 0.0])
    return pos, normals, _grid(n, 1)


TESSELLATORS = {"Sphere": tessellate_sphere, "Disk": tessellate_disk,
                "Cylinder": tessellate_cylinder}


def _shape_kind(shape: object) -> str:
    import mitsuba as mi

    kind = shape.shape_type()
    for name in ("Sphere", "Disk", "Cylinder", "Rectangle", "BSplineCurve", "LinearCurve",
                 "SDFGrid", "Ellipsoids", "EllipsoidsMesh"):
        if kind == getattr(mi.ShapeType, name, None):
            return name
    return "Mesh" if shape.is_mesh() else str(shape).split("[", 1)[0]


def _shape_triangles(shape: object, kind: str, tessellation: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, normals, faces) in world space; normals None-free (face normals if the
    mesh has none)."""
    import mitsuba as mi

    if shape.is_mesh():
        pos = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
        faces = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
        if shape.has_vertex_normals():
            normals = np.array(shape.vertex_normals_buffer(), dtype=np.float64).reshape(-1, 3)
        else:
            normals = None
        return pos, normals, faces
    local_pos, local_n, faces = TESSELLATORS[kind](tessellation)
    to_world = np.array(mi.traverse(shape)["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    pos = local_pos @ to_world[:3, :3].T + to_world[:3, 3]
    # Normals by the inverse transpose (row vectors). Mitsuba's flip_normals is not visible
    # from Python: a flipped shape shows up as a failed validation, not a silent error.
    normals = local_n @ np.linalg.inv(to_world[:3, :3])
    return pos, normals, faces


def scene_geometry(mi_scene: object, tessellation: int = DEFAULT_TESSELLATION) -> Geometry:
    """Every shape of the scene as triangles with their materials; refuses what the
    pipeline cannot draw, naming the shape."""
    chunks, names, tessellated = [], [], []
    for index, shape in enumerate(mi_scene.shapes()):
        name = shape_name(shape, index)
        kind = _shape_kind(shape)
        if not shape.is_mesh() and kind not in TESSELLATORS:
            raise PhongkitError(f"-t raster cannot draw shape {name}: it is a {kind}; the "
                                "pipeline draws meshes, rectangles, cubes, spheres, disks and "
                                "cylinders (render it with -t local)")
        material = material_of(shape, index)
        pos, normals, faces = _shape_triangles(shape, kind, tessellation)
        corners = pos[faces]                                   # (F, 3, 3)
        face_n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        if normals is None:
            vertex_n = np.repeat(face_n[:, None], 3, axis=1)
        else:
            vertex_n = normals[faces]
            # The face normal on the side its vertex normals are.
            flip = np.einsum("fj,fj->f", face_n, vertex_n.sum(axis=1)) < 0
            face_n[flip] = -face_n[flip]
        vertex_n = vertex_n / np.linalg.norm(vertex_n, axis=2, keepdims=True)
        face_n = face_n / np.maximum(np.linalg.norm(face_n, axis=1, keepdims=True), 1e-30)
        n_faces = len(faces)
        # A face id per triangle for meshes; a tessellated shape counts as one face.
        face_id = np.arange(n_faces) if shape.is_mesh() else np.zeros(n_faces)
        per_face = np.concatenate([
            np.repeat(face_n[:, None], 3, 1),
            np.repeat(corners.mean(axis=1)[:, None], 3, 1),
            np.tile(np.concatenate([material.kd, material.ks, material.ka, material.Le]),
                    (n_faces, 3, 1)),
            _material_block(material, index + 1, face_id),
        ], axis=2)
        triangles = np.concatenate([corners, vertex_n, per_face], axis=2)
        chunks.append(triangles.reshape(-1, VERTEX_FLOATS))
        names.append(name)
        tessellated.append(not shape.is_mesh())
    if not chunks:
        raise PhongkitError("-t raster: the scene has no shapes to draw")
    vertices = np.concatenate(chunks).astype(np.float32)
    return Geometry(vertices, names, tessellated, len(vertices) // 3)


def _material_block(material: Material, shape_id: int, face_id: np.ndarray) -> np.ndarray:
    """(F, 3, 4): alpha, lobe + 2 * twosided, shape id (1-based), face id."""
    n_faces = len(face_id)
    block = np.empty((n_faces, 3, 4))
    block[..., 0] = material.alpha
    block[..., 1] = material.lobe + 2 * int(material.twosided)
    block[..., 2] = shape_id
    block[..., 3] = face_id[:, None]
    return block
