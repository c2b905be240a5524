"""The README's equation table names functions that exist (documentation that cannot drift)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _rows() -> list[tuple[str, list[str], list[str]]]:
    """(equations, names in the definition column, files + names of the kernel column)."""
    rows = []
    for line in README.read_text().splitlines():
        m = re.match(r"\| (\d+(?:[–, ]+\d+)*) \| (.+?) \| (.+?) \|$", line)
        if m:
            rows.append((m[1], re.findall(r"`([^`]+)`", m[2]), re.findall(r"`([^`]+)`", m[3])))
    return rows


def _resolve(dotted: str, default: str | None = None) -> object:
    """``a.b.C.d`` below ``hrica``, attributes before submodules (a bare name: an attribute of
    ``default``)."""
    parts = dotted.removeprefix("hrica.").split(".")
    if len(parts) == 1 and default is not None:
        return getattr(_resolve(default), parts[0])
    obj, path = importlib.import_module("hrica"), "hrica"
    for name in parts:
        path += "." + name
        obj = getattr(obj, name) if hasattr(obj, name) else importlib.import_module(path)
    return obj


def test_every_equation_of_the_table_names_existing_definitions_and_kernels():
    rows = _rows()
    eqs = {int(n) for e, _, _ in rows for n in re.findall(r"\d+", e)}
    assert {1, 7, 8, 9, 14, 16, 19, 23} <= eqs
    root = README.parent
    for eq, names, kernels in rows:
        module = None
        for name in names:
            if not all(part.isidentifier() for part in name.split(".")):
                continue  # a formula or a file, not a name
            if "." in name:
                module = name.rsplit(".", 1)[0]
                obj = _resolve(name)
            else:
                obj = _resolve(name, module)
            assert callable(obj), (eq, name)
        files = [k for k in kernels if k.endswith(".py")]
        for path in files:
            text = (root / "hrica" / path).read_text()
            for fn in [k for k in kernels if not k.endswith(".py") and k.isidentifier()]:
                assert re.search(rf"^\s*def {fn}\(|^{fn} = ", text, flags=re.M), (eq, path, fn)
