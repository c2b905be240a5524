"""The README's Python snippets run as written (documentation that cannot drift)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SNIPPETS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_readme_has_python_snippets():
    assert len(SNIPPETS) >= 2


@pytest.mark.parametrize("index", range(len(SNIPPETS)))
def test_readme_snippet_runs(index, capsys):
    exec(compile(SNIPPETS[index], f"README.md snippet {index}", "exec"), {})
    assert capsys.readouterr().out  # every snippet prints its result


def test_ci_runs_the_readme_test_command_verbatim_with_the_pinned_versions():
    ci = (README.parent / ".ci" / "run").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    tests_command = next(b.strip() for b in blocks if "pytest" in b and "venv" in b)
    assert "-c .ci/constraints.txt" in tests_command
    assert tests_command in ci.splitlines()  # the same line, not a paraphrase
    pins = (README.parent / ".ci" / "constraints.txt").read_text().splitlines()
    pinned = {line.split("==")[0].lower() for line in pins if "==" in line}
    assert {"numpy", "scipy", "pin", "coal"} <= pinned  # the references' dependencies are pinned
