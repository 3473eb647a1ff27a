"""The OpenGL context: headless EGL (Mesa llvmpipe on a CPU machine), made on first use.

``import phongkit`` and ``import phongkit.raster`` do not import moderngl or touch EGL;
:func:`gl_context` does, once per process. Where no context can be made (moderngl or the
EGL/Mesa libraries missing, no driver), it raises one :class:`PhongkitError` line that
says what to install.
"""

from __future__ import annotations

from ..errors import PhongkitError

#: What to install where no EGL context can be made (Debian/Ubuntu package names).
INSTALL_HINT = ("install the EGL and Mesa libraries (apt-get install -y libegl1 "
                "libgl1-mesa-dri) and moderngl (pip install moderngl)")
#: The GL version the shaders are written for (``#version 330 core``).
REQUIRED_GL = 330

_context = None
_failure: str | None = None


def gl_context():  # noqa: ANN201 - a moderngl.Context (moderngl is imported lazily)
    """The process's standalone OpenGL context (EGL, no display), made on first call."""
    global _context, _failure
    if _context is not None:
        return _context
    if _failure is not None:
        raise PhongkitError(_failure)
    try:
        import moderngl
    except ImportError as e:
        _failure = f"-t raster needs moderngl ({e}); {INSTALL_HINT}"
        raise PhongkitError(_failure) from None
    try:
        _context = moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL)
    except Exception as e:  # noqa: BLE001 - glcontext raises plain Exceptions
        reason = " ".join(str(e).split()) or type(e).__name__
        _failure = f"-t raster cannot create an OpenGL context through EGL ({reason}); " \
                   f"{INSTALL_HINT}"
        raise PhongkitError(_failure) from None
    return _context


def gl_available() -> tuple[bool, str]:
    """(True, renderer) if a context can be made, else (False, the one-line reason)."""
    try:
        return True, renderer_string()
    except PhongkitError as e:
        return False, str(e)


def renderer_string() -> str:
    """The GL renderer and version, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits), 4.5 (Core
    Profile) Mesa 22.3.6`` (provenance of every raster image)."""
    info = gl_context().info
    return f"{info['GL_RENDERER']}, {info['GL_VERSION']}"
