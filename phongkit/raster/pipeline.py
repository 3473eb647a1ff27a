"""Drawing a loaded scene with OpenGL: the shadow maps, then one pass of the scene.

The scene's triangles, materials and lights go to the GPU once per :class:`Rasteriser`;
each :meth:`Rasteriser.draw` is one frame: one draw call into seven float32 targets
(the image, local_phong's AOVs ``ambient``, ``diffuse``, ``specular``, ``emission``, the
world position, and ids: shape, face and the lights the shadow map lets through), then a
read-back with the rows flipped (GL counts them from the bottom).
"""

from __future__ import annotations

import importlib.resources
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import PhongkitError
from .camera import Camera, scene_camera
from .context import gl_context
from .geometry import DEFAULT_TESSELLATION, VERTEX_LAYOUT, Geometry, scene_geometry
from .lights import DIRECTIONAL, FORM_CODES, MAX_LIGHTS, Shading, scene_shading

SHADINGS = ("flat", "gouraud", "phong")
SHADING_CODES = {"flat": 0, "gouraud": 1, "phong": 2}
#: Texels per side of each shadow-map face (the validated default).
DEFAULT_SHADOW_MAP = 1024
#: The targets of the scene pass, in attachment order.
TARGETS = ("image", "ambient", "diffuse", "specular", "emission", "position", "ids")
#: The AOVs of the local technique's layout (docs/design.md 3.2).
AOV_TARGETS = ("ambient", "diffuse", "specular", "emission")
#: Stored where nothing was drawn into a shadow map (a "distance" nothing exceeds).
FAR_AWAY = 3.0e38


def shader_text(name: str) -> str:
    """A GLSL file shipped in phongkit/raster/shaders."""
    return (importlib.resources.files(__package__) / "shaders" / name).read_text("utf-8")


def program_source(stage: str, shading: str, body: str | None = None) -> str:
    """``#version``, the defines, the model (model.glsl), then the stage's own code
    (``body``: a user's fragment shader in place of scene.frag)."""
    header = "\n".join([
        "#version 330 core",
        f"#define MAX_LIGHTS {MAX_LIGHTS}",
        *(f"#define SHADING_{name.upper()} {code}" for name, code in SHADING_CODES.items()),
        f"#define SHADING {SHADING_CODES[shading]}",
        ""])
    # A user's shader comes after its interface, whose last line restarts the line count
    # (the compiler's messages then give the lines of the user's file).
    own = (shader_text(f"scene.{stage}") if body is None
           else shader_text("user_interface.glsl") + body)
    return header + shader_text("model.glsl") + own


@dataclass
class Frame:
    """One drawn frame, read back: every target (H, W, 4) float32, rows top-down."""

    targets: dict[str, np.ndarray]
    draw_ms: float          # the draw call until the GPU finished it
    read_ms: float          # reading the targets back
    shadow_ms: float = 0.0  # the shadow maps drawn for it (0 without shadows)
    extra: dict = field(default_factory=dict)

    def rgb(self, name: str) -> np.ndarray:
        return np.ascontiguousarray(self.targets[name][..., :3])


class Rasteriser:
    """The scene on the GPU: vertex buffer, lights, framebuffers; draws frames."""

    def __init__(self, scene: object, tessellation: int = DEFAULT_TESSELLATION,
                 shadow_map: int = DEFAULT_SHADOW_MAP) -> None:
        self.ctx = gl_context()
        mi_scene = scene.mi_scene
        self.geometry: Geometry = scene_geometry(mi_scene, tessellation)
        self.shading: Shading = scene_shading(mi_scene, scene.local_config)
        if self.shading.form not in FORM_CODES:
            raise PhongkitError(f"-t raster: unknown local_phong form {self.shading.form!r}")
        positions = self.geometry.vertices[:, :3].astype(np.float64)
        probe = scene_camera(scene.mi_sensor)
        eye_z = -(positions @ probe.view[:3, :3].T + probe.view[:3, 3])[:, 2]
        self.camera: Camera = scene_camera(scene.mi_sensor, depth_range=(
            float(eye_z.min()), float(eye_z.max())))
        sphere = mi_scene.bbox().bounding_sphere()
        self.scene_sphere = (*(float(v) for v in np.ravel(sphere.center)),
                             1.01 * float(np.ravel(sphere.radius)[0]))
        self.tessellation = int(tessellation)
        self.shadow_map = int(shadow_map)
        if self.shadow_map * 6 > self.ctx.info["GL_MAX_TEXTURE_SIZE"]:
            raise PhongkitError(f"--shadow-map {shadow_map} is more than this GL allows "
                                f"(6 faces of at most {self.ctx.info['GL_MAX_TEXTURE_SIZE'] // 6}"
                                " texels); give a smaller one")
        self.vbo = self.ctx.buffer(self.geometry.vertices.tobytes())
        self._programs: dict[tuple, object] = {}
        self._atlas = None
        self._warm: set[tuple] = set()
        # Directional lights' shadow windows (u0, v0, u1, v1), fitted per frame.
        self.windows = [(-1.0, -1.0, 1.0, 1.0)] * len(self.shading.lights)
        width, height = self.camera.resolution
        self.targets = [self.ctx.texture((width, height), 4, dtype="f4") for _ in TARGETS]
        for texture in self.targets:
            texture.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        self.depth = self.ctx.depth_renderbuffer((width, height))
        self.fbo = self.ctx.framebuffer(color_attachments=self.targets,
                                        depth_attachment=self.depth)

    # ------------------------------------------------------------------
    #  Programs and uniforms
    # ------------------------------------------------------------------

    def program(self, shading: str, fragment: str | None = None):  # noqa: ANN201
        key = (shading, fragment)
        if key not in self._programs:
            try:
                program = self.ctx.program(
                    vertex_shader=program_source("vert", shading),
                    fragment_shader=program_source("frag", shading, fragment))
            except Exception as e:  # noqa: BLE001 - moderngl raises its own Error
                raise PhongkitError("-t raster: the GLSL shader does not compile: "
                                    + " ".join(str(e).split())[:600]) from None
            attributes = [name for name, _ in VERTEX_LAYOUT]
            formats = " ".join(f"{n}f" if name in program else f"{n * 4}x"
                               for name, n in VERTEX_LAYOUT)
            used = [name for name in attributes if name in program]
            vao = self.ctx.vertex_array(program, [(self.vbo, formats, *used)])
            self._programs[key] = (program, vao)
        return self._programs[key]

    def _set_uniforms(self, program: object, shadows: bool) -> None:
        s, cam = self.shading, self.camera
        values = {
            "pk_form": FORM_CODES[s.form], "ambient_intensity": s.ambient,
            "pk_kc": s.kc, "pk_kl": s.kl, "pk_kq": s.kq,
            "pk_hide_emitters": s.hide_emitters, "pk_orthographic": cam.orthographic,
            "pk_eye": tuple(cam.eye), "pk_forward": tuple(cam.forward),
            "pk_view_projection": tuple(cam.view_projection.T.ravel()),
            "light_count": len(s.lights), "pk_shadows": bool(shadows),
            "pk_shadow_size": self.shadow_map, "pk_scene_sphere": self.scene_sphere,
            "pk_shadow_atlas": 0,
        }
        lights = s.lights
        pad = MAX_LIGHTS - len(lights)
        arrays = {
            "pk_light_kind": [lt.kind for lt in lights] + [0] * pad,
            "pk_light_position": [tuple(lt.position) for lt in lights],
            "pk_light_direction": [tuple(lt.direction) for lt in lights],
            "pk_light_intensity": [lt.intensity for lt in lights],
            "pk_light_spot": [lt.spot for lt in lights],
            "pk_light_diffuse_scale": [lt.diffuse_scale for lt in lights],
            "pk_light_specular_scale": [lt.specular_scale for lt in lights],
            "pk_light_u": [tuple(self._light_basis(lt)[0]) for lt in lights],
            "pk_light_v": [tuple(self._light_basis(lt)[1]) for lt in lights],
            "pk_light_window": list(self.windows),
            # GLSL matrices are column-major: the transpose's rows are the columns
            "pk_light_frame": [tuple(np.asarray(lt.frame).T.ravel()) for lt in lights],
        }
        for name, value in values.items():
            if name in program:
                program[name].value = value
        for name, items in arrays.items():
            if name not in program or not lights:
                continue
            if name != "pk_light_kind":
                width = len(items[0])
                items = [*items, *([(0.0,) * width] * pad)]
            program[name].value = items

    @staticmethod
    def _light_basis(light: object) -> tuple[np.ndarray, np.ndarray]:
        """Two unit vectors across a directional light (its shadow map's u and v)."""
        d = np.asarray(light.direction, dtype=np.float64)
        helper = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
        u = np.cross(d, helper)
        u /= max(np.linalg.norm(u), 1e-30)
        return u, np.cross(d, u)

    # ------------------------------------------------------------------
    #  Shadow maps
    # ------------------------------------------------------------------

    def fit_windows(self, visible: np.ndarray) -> None:
        """Fit each directional light's shadow map to the visible surface: the (u, v)
        extent of the drawn positions (any occluder of them projects inside it too)."""
        centre = np.array(self.scene_sphere[:3])
        radius = self.scene_sphere[3]
        for i, light in enumerate(self.shading.lights):
            if light.kind != DIRECTIONAL:
                continue
            if len(visible) == 0:
                self.windows[i] = (-radius, -radius, radius, radius)
                continue
            u, v = self._light_basis(light)
            q = visible - centre
            uv = np.stack([q @ u, q @ v], axis=1)
            low, high = uv.min(axis=0), uv.max(axis=0)
            pad = 2.0 * max(float((high - low).max()), 1e-6 * radius) / self.shadow_map
            self.windows[i] = (*(low - pad), *(high + pad))

    def draw_shadow_maps(self) -> float:
        """Draw every light's shadow map into the atlas; returns the milliseconds."""
        import moderngl

        ctx, n = self.ctx, self.shadow_map
        lights = self.shading.lights
        if self._atlas is None:
            size = (6 * n, max(len(lights), 1) * n)
            self._atlas = ctx.texture(size, 1, dtype="f4")
            self._atlas.filter = (ctx.NEAREST, ctx.NEAREST)
            self._atlas_fbo = ctx.framebuffer(color_attachments=[self._atlas])
            self._shadow_program = ctx.program(
                vertex_shader="#version 330 core\n" + shader_text("shadow.vert"),
                fragment_shader="#version 330 core\n" + shader_text("shadow.frag"))
            self._shadow_vao = ctx.vertex_array(self._shadow_program, [
                (self.vbo, "3f " + " ".join(f"{k * 4}x" for _, k in VERTEX_LAYOUT[1:]),
                 "in_position")])
        start = time.perf_counter()
        program, fbo = self._shadow_program, self._atlas_fbo
        fbo.use()
        fbo.clear(FAR_AWAY, FAR_AWAY, FAR_AWAY, FAR_AWAY, viewport=(0, 0, *self._atlas.size))
        # Nearest surface = smallest distance: min-blending, no depth buffer, no culling
        # (Mitsuba's shadow rays stop at back faces too).
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_equation = moderngl.MIN
        program["scene_sphere"].value = self.scene_sphere
        for i, light in enumerate(lights):
            directional = light.kind == DIRECTIONAL
            program["directional"].value = directional
            program["light_direction"].value = tuple(light.direction)
            if directional:
                u, v = self._light_basis(light)
                program["light_u"].value, program["light_v"].value = tuple(u), tuple(v)
                program["window"].value = self.windows[i]
                fbo.viewport = (0, i * n, n, n)
                self._shadow_vao.render(moderngl.TRIANGLES)
                continue
            program["light_position"].value = tuple(light.position)
            for face in range(6):
                program["axis"].value = face // 2
                program["side"].value = -1.0 if face % 2 else 1.0
                fbo.viewport = (face * n, i * n, n, n)
                self._shadow_vao.render(moderngl.TRIANGLES)
        ctx.blend_equation = moderngl.FUNC_ADD
        ctx.disable(moderngl.BLEND)
        ctx.finish()
        return 1000 * (time.perf_counter() - start)

    # ------------------------------------------------------------------
    #  A frame
    # ------------------------------------------------------------------

    def draw(self, shading: str = "phong", shadows: bool = False,
             fragment: str | None = None, repeats: int = 1) -> Frame:
        """Draw one frame (``repeats`` times: the fastest is its time) and read it back.

        ``fragment``: a user's fragment shader (the interface in user_interface.glsl)
        writing the image in place of phongkit's model.
        """
        import moderngl

        if shading not in SHADINGS:
            raise PhongkitError(f"shading must be one of {', '.join(SHADINGS)}, got "
                                f"{shading!r}")
        shadows = shadows and bool(self.shading.lights)
        shadow_ms = 0.0
        if shadows and any(lt.kind == DIRECTIONAL for lt in self.shading.lights):
            # A depth pre-pass: where the camera sees, for the directional lights' maps.
            start = time.perf_counter()
            pre = self.draw(shading, shadows=False)
            drawn = pre.targets["ids"][..., 0] > 0
            self.fit_windows(pre.targets["position"][drawn][:, :3].astype(np.float64))
            shadow_ms += 1000 * (time.perf_counter() - start)
        if shadows:
            if self._atlas is None:  # the first draw compiles the shadow program
                self.draw_shadow_maps()
            shadow_ms += self.draw_shadow_maps()
        # The driver compiles a program (and a variant per state) at its first draw.
        fresh = (shading, fragment, shadows) not in self._warm
        self._warm.add((shading, fragment, shadows))
        program, vao = self.program(shading, fragment)
        self._set_uniforms(program, shadows)
        if self._atlas is not None:
            self._atlas.use(location=0)
        ctx = self.ctx
        self.fbo.use()
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        times = []
        if fresh:  # not a frame's cost
            vao.render(moderngl.TRIANGLES)
            ctx.finish()
        for _ in range(max(1, repeats)):
            start = time.perf_counter()
            self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            vao.render(moderngl.TRIANGLES)
            ctx.finish()
            times.append(1000 * (time.perf_counter() - start))
        start = time.perf_counter()
        width, height = self.camera.resolution
        targets = {}
        for name, texture in zip(TARGETS, self.targets):
            data = np.frombuffer(texture.read(), dtype=np.float32).reshape(height, width, 4)
            targets[name] = data[::-1].copy()  # GL's rows run bottom-up
        read_ms = 1000 * (time.perf_counter() - start)
        return Frame(targets, min(times), read_ms, shadow_ms)
