"""The public API's docstrings document their parameters in numpydoc sections.

The project's convention (issue 19): ``Parameters`` / ``Returns`` / ``Raises`` sections
with ``----------`` underlines, a parameter's name on its own line and its text indented
below it, as in :mod:`phongkit.techniques`. This holds every public function to it: a
function that takes arguments has a ``Parameters`` section naming every one of them.
"""

from __future__ import annotations

import inspect
import re
import sys

import pytest

from phongkit import comparison, ladder, metric_registry, rendering, scenes, sweeps, testing
from phongkit import report as report_
from phongkit.raster import frontend, user_shader

pytestmark = pytest.mark.skipif(sys.flags.optimize >= 2, reason="-OO strips docstrings")

FUNCTIONS = [
    scenes.load_scene, scenes.bundled_scenes, scenes.resolve_scene_path,
    rendering.render, rendering.combine, rendering.moment_variance, rendering.integrator_dict,
    comparison.compare, comparison.render_reference, comparison.output_files,
    comparison.Comparison.save, comparison.Comparison.to_json,
    sweeps.sweep, sweeps.parse_param, sweeps.parse_values,
    report_.write_report, report_.write_scene_page,
    metric_registry.register, metric_registry.resolve, ladder.register,
    frontend.render_raster, frontend.render_technique, user_shader.check_shader,
    *(getattr(testing, name) for name in testing.__all__
      if inspect.isfunction(getattr(testing, name))),
    testing.write_difference_images,
]

#: Dataclasses whose fields are their parameters: the section must be there (fields with
#: a ``#:`` comment beside them may be documented there instead).
CLASSES = [scenes.Scene, rendering.Image, comparison.Comparison, testing.Tolerances]

SECTION = re.compile(r"^(\w[\w ]*)\n-{3,}$", re.M)


def _sections(doc: str) -> dict[str, str]:
    """numpydoc section title -> its body."""
    heads = list(SECTION.finditer(doc))
    return {m.group(1): doc[m.end():heads[i + 1].start() if i + 1 < len(heads) else None]
            for i, m in enumerate(heads)}


def _documented(body: str) -> set[str]:
    """The parameter names of a Parameters section: its unindented lines, ``a, b`` and
    ``**keywords`` included."""
    names: set[str] = set()
    for line in body.splitlines():
        if line and not line[0].isspace():
            names.update(n.strip().lstrip("*") for n in line.split(":")[0].split(","))
    return names


def _parameters(function: object) -> list[str]:
    return [p for p in inspect.signature(function).parameters if p not in ("self", "cls")]


@pytest.mark.parametrize("function", FUNCTIONS, ids=lambda f: f.__qualname__)
def test_public_function_docstring_is_numpydoc(function: object) -> None:
    doc = inspect.getdoc(function)
    assert doc, f"{function.__qualname__} has no docstring"
    assert "Args:" not in doc, f"{function.__qualname__}: Google-style Args: section"
    sections = _sections(doc)
    assert "Returns" in sections, f"{function.__qualname__}: no Returns section"
    parameters = _parameters(function)
    if not parameters:
        return
    assert "Parameters" in sections, f"{function.__qualname__}: no Parameters section"
    missing = [p for p in parameters if p not in _documented(sections["Parameters"])]
    assert not missing, f"{function.__qualname__}: parameters not documented: {missing}"


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_public_class_docstring_has_parameters(cls: type) -> None:
    sections = _sections(inspect.getdoc(cls) or "")
    assert "Parameters" in sections, f"{cls.__name__}: no Parameters section"
    assert _documented(sections["Parameters"]) <= set(_parameters(cls)), \
        f"{cls.__name__}: documents a field it does not have"


def test_the_checker_sees_a_google_style_docstring() -> None:
    def google(a: int, b: int) -> int:
        """Add.

        Args:
            a: one.
            b: other.
        """
        return a + b

    assert "Parameters" not in _sections(inspect.getdoc(google))
    numpy = "Add.\n\nParameters\n----------\na, **b\n    text\nc\n    more\n\nReturns\n-------\nint"
    assert _documented(_sections(numpy)["Parameters"]) == {"a", "b", "c"}
