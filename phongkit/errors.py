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


class PhongkitWarning(UserWarning):
    """Something a user should know, which does not stop the work."""
