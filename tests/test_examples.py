"""Every script in examples/ runs to completion with no arguments, as a user would run it.

Each runs as a subprocess in an empty working directory (where the examples
write their ``out/`` files), with the package on the path as the tests have
it. What each one must show is checked on its output, not only its exit code.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))

#: what the output of each example must contain (a script missing here fails the test)
EXPECT: dict[str, list[str]] = {
    "simulate_and_locate.py": ["status    ok", "error "],
    "match_map_figure.py": ["wrote out/match_map.png", ", ok)"],
    "model_mismatch_study.py": ["stated scene", "all of the above", "floor Gamma 0.7"],
    "record_and_replay.py": ["recorded 5 captures, 5 annotations", "   4 ok "],
}

#: files each example writes under its working directory
WRITES: dict[str, list[str]] = {
    "match_map_figure.py": ["out/match_map.png"],
    "record_and_replay.py": ["out/emulated.usig"],
}


def test_there_are_at_least_four_examples_each_with_a_docstring():
    assert len(SCRIPTS) >= 4
    for script in SCRIPTS:
        doc = ast.get_docstring(ast.parse(script.read_text()))
        assert doc and len(doc.split()) > 20, f"{script.name} needs a docstring saying what it shows"
        assert script.name in EXPECT, f"add {script.name} to EXPECT"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_example_runs_to_completion(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=900)  # a hang guard, not a speed check
    assert r.returncode == 0, r.stderr[-3000:]
    for text in EXPECT[script.name]:
        assert text in r.stdout, f"{text!r} not in the output:\n{r.stdout}"
    for rel in WRITES.get(script.name, []):
        assert (tmp_path / rel).stat().st_size > 1000, rel
