"""The scene's camera as OpenGL matrices (docs/design.md 3.7).

Mitsuba's camera space has x to the left, y up and z forward; OpenGL's eye space x to the
right, y up and z backward. So ``view = diag(-1, 1, -1, 1) . inverse(to_world)``, and the
projection reproduces Mitsuba's film mapping: the horizontal field of view is ``x_fov``
(already resolved from ``fov_axis``), the vertical one follows from the aspect W/H; an
orthographic camera maps camera-space x in [-1, 1] to the film's width and y in
[-1/aspect, 1/aspect] to its height. GL's rows run bottom-up: read-back flips them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PhongkitError

#: Mitsuba camera space -> OpenGL eye space.
MITSUBA_TO_GL = np.diag([-1.0, 1.0, -1.0, 1.0])


@dataclass
class Camera:
    """What the shaders need of the camera (matrices row-major, float64)."""

    view: np.ndarray          # world -> GL eye space
    projection: np.ndarray    # GL eye -> clip space
    eye: np.ndarray           # camera position in world space (perspective)
    forward: np.ndarray       # viewing direction in world space (orthographic: v = -forward)
    orthographic: bool
    resolution: tuple[int, int]

    @property
    def view_projection(self) -> np.ndarray:
        return self.projection @ self.view


def _matrix(transform: object) -> np.ndarray:
    """A Mitsuba (Affine)Transform4f -> a 4x4 float64 numpy matrix."""
    return np.array(transform.matrix, dtype=np.float64).reshape(4, 4)


def scene_camera(sensor: object, depth_range: tuple[float, float] | None = None) -> Camera:
    """The OpenGL camera of a Mitsuba sensor (the scene's: ``scene.mi_sensor``):
    perspective or orthographic.

    ``depth_range`` (nearest, farthest depth of the geometry along the view) tightens the
    clip planes where that clips nothing Mitsuba would draw: the depth buffer then
    resolves surfaces a few millimetres apart.
    """
    import mitsuba as mi

    kind = str(sensor).split("[", 1)[0]
    params = mi.traverse(sensor)
    film = sensor.film()
    width, height = (int(v) for v in film.size())
    crop = tuple(int(v) for v in film.crop_size())
    if crop != (width, height):
        raise PhongkitError(f"-t raster draws whole films; the film's crop ({crop[0]}x"
                            f"{crop[1]} of {width}x{height}) is not supported: remove the "
                            "crop_* properties")
    to_world = _matrix(params["to_world"])
    view = MITSUBA_TO_GL @ np.linalg.inv(to_world)
    near, far = float(params["near_clip"]), float(params["far_clip"])
    if depth_range is not None:
        nearest, farthest = depth_range
        near = max(near, 0.99 * nearest) if nearest > near else near
        far = min(far, 1.01 * farthest) if farthest > near else far
    aspect = width / height
    eye = to_world[:3, 3].copy()
    forward = to_world[:3, 2] / np.linalg.norm(to_world[:3, 2])

    if kind.startswith("PerspectiveCamera"):
        offsets = [float(np.asarray(params[k]).ravel()[0]) for k in
                   ("principal_point_offset_x", "principal_point_offset_y")]
        if any(offsets):
            raise PhongkitError("-t raster does not shift the principal point; remove the "
                                "camera's principal_point_offset_x/y")
        x_fov = float(np.asarray(params["x_fov"]).ravel()[0])
        fx = 1.0 / math.tan(math.radians(x_fov) / 2)
        projection = np.array([
            [fx, 0, 0, 0],
            [0, fx * aspect, 0, 0],
            [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0, 0, -1, 0]])
        return Camera(view, projection, eye, forward, False, (width, height))
    if kind.startswith("OrthographicCamera"):
        projection = np.array([
            [1, 0, 0, 0],
            [0, aspect, 0, 0],
            [0, 0, -2 / (far - near), -(far + near) / (far - near)],
            [0, 0, 0, 1]])
        return Camera(view, projection, eye, forward, True, (width, height))
    raise PhongkitError(f"-t raster draws perspective and orthographic cameras; the scene's "
                        f"sensor is a {kind}: use one of those")
