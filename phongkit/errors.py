"""The exception types phongkit raises for anything a user can fix."""


class PhongkitError(Exception):
    """A problem with the user's input or environment.

    The message is one line that names the problem and the fix; the CLI prints
    it as ``phongkit: error: <message>`` and exits with status 2.
    """


class InvalidValueError(PhongkitError, ValueError):
    """An argument has the right type but a value phongkit cannot honour (spp 2**40)."""


class InvalidTypeError(PhongkitError, TypeError):
    """An argument has the wrong type (a scene name where a loaded Scene is needed)."""


class ExrFileError(PhongkitError):
    """An EXR file is missing, unreadable, truncated or not an EXR at all."""


class ImageMismatchError(PhongkitError):
    """Two images that should be compared differ in size or channels."""


def describe_shape(shape: tuple[int, ...]) -> str:
    """``(48, 64, 3)`` -> ``"64x48 (WxH) x 3 channels"``; other ranks verbatim."""
    if len(shape) == 3:
        return f"{shape[1]}x{shape[0]} (WxH) x {shape[2]} channels"
    if len(shape) == 2:
        return f"{shape[1]}x{shape[0]} (WxH) x 1 channel"
    return f"shape {tuple(shape)}"


def check_same_shape(a: object, b: object,
                     names: tuple[str, str] = ("actual", "reference")) -> None:
    """Raise :class:`ImageMismatchError` unless arrays ``a`` and ``b`` have the same shape.

    The message is one line naming both images by ``names`` and their sizes. (Here, not
    in :mod:`phongkit.exr` or :mod:`phongkit.metrics`: both use it, and neither should
    import the other.)
    """
    shape_a, shape_b = tuple(a.shape), tuple(b.shape)  # type: ignore[attr-defined]
    if shape_a != shape_b:
        raise ImageMismatchError(
            f"image size mismatch: {names[0]} is {describe_shape(shape_a)} but {names[1]} is "
            f"{describe_shape(shape_b)}; compare images of the same resolution and channels"
        )


class PhongkitWarning(UserWarning):
    """Something a user should know, which does not stop the work."""
