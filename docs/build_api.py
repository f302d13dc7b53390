"""Build the API reference from the docstrings (pdoc), strictly: a broken docstring fails the build.

Two steps, both fatal on any problem:

1. **Docstring check** of the public API (every name of ``workbench.__all__``
   and the public methods of its classes): numpydoc section headers must be
   known names underlined to their length, and a ``Parameters`` section must
   document exactly the signature's parameters. The names in
   :data:`FULL_SECTIONS` must also have Parameters, Returns, Raises and
   Examples sections where they apply.
2. **pdoc** renders :data:`MODULES` to HTML (``build/api`` by default) with
   ``docformat="numpy"``; any warning pdoc raises (a module that fails to
   import, a docstring it cannot render) is an error.

Run: ``python docs/build_api.py [-o build/api]``; CI runs it after the tests.
"""

from __future__ import annotations

import argparse
import inspect
import re
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

#: Modules rendered into the reference (the viewer and the CLI are thin and left out).
#: The checkout's package is documented (and checked), not a copy installed in
#: site-packages: with a non-editable install (CI's ``pip install .``) pdoc would
#: otherwise find two ``workbench`` packages and warn, failing the strict build.
ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

MODULES = ["workbench", "workbench.scene", "workbench.errors", "workbench.physics",
           "workbench.dsp", "workbench.match", "workbench.capture", "workbench.device"]

SECTIONS = {"Parameters", "Other Parameters", "Returns", "Yields", "Receives", "Raises", "Warns",
            "Warnings", "See Also", "Notes", "References", "Examples", "Attributes", "Methods"}

#: Public functions that must carry the full set of numpydoc sections.
FULL_SECTIONS = ["workbench.load_scene", "workbench.Synthesiser", "workbench.Synthesiser.capture",
                 "workbench.Synthesiser.samples", "workbench.scene.find_scene"]


def sections(doc: str) -> dict[str, list[str]]:
    """numpydoc sections of a docstring: header -> its lines (dedented). Raises ValueError."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {}
    current: list[str] | None = None
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and re.fullmatch(r"\s*-{3,}\s*", nxt):
            header = line.strip()
            if header not in SECTIONS:
                raise ValueError(f"unknown section {header!r}")
            if len(nxt.strip()) != len(header):
                raise ValueError(f"underline of {header!r} is {len(nxt.strip())} long, not {len(header)}")
            if header in out:
                raise ValueError(f"section {header!r} appears twice")
            current = out[header] = []
            i += 2
            continue
        if current is not None:
            current.append(line)
        i += 1
    return out


def documented_parameters(lines: list[str]) -> list[str]:
    """Names in a Parameters section: the unindented ``name : type`` / ``a, b : type`` lines."""
    names: list[str] = []
    for line in lines:
        if line and not line[0].isspace():
            head = line.split(" : ", 1)[0].strip()
            names += [n.strip().lstrip("*") for n in head.split(",") if n.strip()]
    return names


def check(obj: Callable[..., Any], name: str, *, full: bool = False) -> list[str]:
    """Problems with the docstring of ``obj`` (empty list: none)."""
    doc = inspect.getdoc(obj)
    if not doc:
        return [f"{name}: no docstring"]
    try:
        secs = sections(doc)
    except ValueError as exc:
        return [f"{name}: {exc}"]
    problems: list[str] = []
    target = obj.__init__ if inspect.isclass(obj) else obj  # type: ignore[misc]
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        sig = None
    if sig is not None and "Parameters" in secs:
        have = [p for p in sig.parameters if p not in ("self", "cls")]
        documented = documented_parameters(secs["Parameters"])
        for p in documented:
            if p not in have:
                problems.append(f"{name}: documents {p!r}, which is not a parameter")
        for p in have:
            if p not in documented:
                problems.append(f"{name}: parameter {p!r} is not documented")
    if full:
        want = ["Parameters", "Examples"]
        if not inspect.isclass(obj):
            want.append("Returns")
        if "raise " in inspect.getsource(target) or inspect.isclass(obj):
            want.append("Raises")
        problems += [f"{name}: no {s} section" for s in want if s not in secs]
    return problems


def public_api() -> Iterator[tuple[str, Any]]:
    """(dotted name, object) of every public name of ``workbench`` and its classes' methods."""
    import workbench

    for attr in workbench.__all__:
        if attr.startswith("__"):
            continue
        obj = getattr(workbench, attr)
        yield f"workbench.{attr}", obj
        if inspect.isclass(obj) and not issubclass(obj, BaseException):
            for meth, fn in vars(obj).items():
                if not meth.startswith("_") and inspect.isfunction(fn):
                    # through the class, so a method documented by a base class inherits its doc
                    yield f"workbench.{attr}.{meth}", getattr(obj, meth)


def check_public_api() -> list[str]:
    from workbench.scene import find_scene

    problems: list[str] = []
    for name, obj in [*public_api(), ("workbench.scene.find_scene", find_scene)]:
        if callable(obj):
            problems += check(obj, name, full=name in FULL_SECTIONS)
    return problems


def render(output: Path, modules: list[str] = MODULES) -> list[str]:
    """Render ``modules`` with pdoc into ``output``; the problems pdoc reported."""
    import pdoc
    import pdoc.render

    pdoc.render.configure(docformat="numpy", search=True, show_source=True,
                          footer_text="workbench API reference")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # a dependency's deprecation notice at import is not a problem of our docstrings
        for category in (DeprecationWarning, PendingDeprecationWarning, FutureWarning):
            warnings.simplefilter("ignore", category)
        try:
            pdoc.pdoc(*modules, output_directory=output)
        except RuntimeError as exc:  # a listed module that does not import
            return [f"pdoc: {exc}: {exc.__cause__!r}"]
    return [f"pdoc: {w.category.__name__}: {w.message}" for w in caught]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=Path("build") / "api")
    args = ap.parse_args()
    problems = check_public_api()
    if not problems:
        problems = render(args.output)
    for p in problems:
        print(f"docs: {p}", file=sys.stderr)
    if problems:
        print(f"docs: {len(problems)} problem(s); API reference not built", file=sys.stderr)
        return 1
    print(f"docs: API reference written to {args.output}/index.html", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
