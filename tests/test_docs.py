"""The API reference's strict docstring check: it passes on the public API and fails on broken docstrings.

``docs/build_api.py`` (run by CI after the tests) checks the docstrings and
then renders them with pdoc; here the check itself is exercised on
deliberately broken docstrings, so that "strict" is known to mean something.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"
spec = importlib.util.spec_from_file_location("build_api", DOCS / "build_api.py")
assert spec is not None and spec.loader is not None
build_api = importlib.util.module_from_spec(spec)
spec.loader.exec_module(build_api)


def good(x: float, *, scale: float = 1.0) -> float:
    """Scale a number.

    Parameters
    ----------
    x : float
        The number.
    scale : float
        The factor.

    Returns
    -------
    float

    Examples
    --------
    >>> good(2.0, scale=3.0)
    6.0
    """
    return x * scale


def misspelt_section(x: float) -> float:
    """Bad.

    Parameter
    ---------
    x : float
    """
    return x


def short_underline(x: float) -> float:
    """Bad.

    Parameters
    ------
    x : float
    """
    return x


def stale_parameters(x: float, y: float) -> float:
    """Bad.

    Parameters
    ----------
    x, z : float
    """
    return x + y


def test_a_good_docstring_passes_even_the_full_check():
    assert build_api.check(good, "good", full=True) == []


def test_broken_docstrings_fail():
    assert "unknown section 'Parameter'" in build_api.check(misspelt_section, "f")[0]
    assert "underline" in build_api.check(short_underline, "f")[0]
    problems = build_api.check(stale_parameters, "f")
    assert any("'z', which is not a parameter" in p for p in problems)
    assert any("parameter 'y' is not documented" in p for p in problems)
    assert build_api.check(lambda: None, "f") == ["f: no docstring"]
    full = build_api.check(stale_parameters, "f", full=True)
    assert "f: no Examples section" in full and "f: no Returns section" in full


def test_the_public_api_passes():
    assert build_api.check_public_api() == []


def test_pdoc_problems_fail_the_build(tmp_path, monkeypatch):
    pkg = tmp_path / "brokenpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""A package."""\n')
    (pkg / "sub.py").write_text('"""A submodule that does not import."""\nimport no_such_module_xyz\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    problems = build_api.render(tmp_path / "html", ["brokenpkg"])
    assert problems and "brokenpkg.sub" in problems[0] and "no_such_module_xyz" in problems[0]
    assert build_api.render(tmp_path / "html", ["workbench.errors"]) == []
    assert (tmp_path / "html" / "workbench" / "errors.html").is_file()
