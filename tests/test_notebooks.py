"""The notebooks in ``notebooks/`` run top to bottom in a fresh kernel, and the notebook helper.

The notebook tests are marked ``notebooks`` (deselect with ``-m "not notebooks"``). Each
notebook is executed with nbclient in a temporary working directory by a kernel running this
interpreter (``sys.executable``) with ``PYTHONPATH`` set to the directory of the ``hrica``
this test imported, so the kernel sees the same package (the checkout, or the editable
install in CI). The notebooks check their own claims with ``assert``: any cell error fails.
Set ``HRICA_NOTEBOOK_OUTPUT_DIR`` to keep the executed notebooks with their outputs.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest

import hrica
from hrica.exceptions import InvalidParameterError

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: The notebooks the issue asks for; each must exist.
EXPECTED = (
    "01_kinematics",
    "02_perception",
    "03_experiments",
    "04_live_view",
    "05_replay_bag",
    "06_urdf_capsules",
)
#: Seconds a single cell may take (the experiments' cell on a loaded 2-core machine).
CELL_TIMEOUT = 600
HRICA_ROOT = Path(hrica.__file__).resolve().parents[1]


def _kernel_manager(tmp_path: Path):
    """A kernel manager whose only kernel is this interpreter with this hrica on its path."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    spec_dir = tmp_path / "kernels" / "hrica-test"
    spec_dir.mkdir(parents=True)
    env = {
        "PYTHONPATH": os.pathsep.join(
            p for p in (str(HRICA_ROOT), os.environ.get("PYTHONPATH", "")) if p
        ),
        "OPENBLAS_NUM_THREADS": "1",
        "MPLBACKEND": "module://matplotlib_inline.backend_inline",
    }
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "hrica test kernel",
        "language": "python",
        "env": env,
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec))
    ksm = KernelSpecManager(kernel_dirs=[str(tmp_path / "kernels")], ensure_native_kernel=False)
    return KernelManager(kernel_name="hrica-test", kernel_spec_manager=ksm)


def _execute(nb, tmp_path: Path):
    from nbclient import NotebookClient

    work = tmp_path / "work"
    work.mkdir()
    client = NotebookClient(
        nb,
        km=_kernel_manager(tmp_path),
        timeout=CELL_TIMEOUT,
        allow_errors=False,
        resources={"metadata": {"path": str(work)}},
    )
    client.execute()
    return nb, work


def _outputs_text(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", []))


def test_every_expected_notebook_exists() -> None:
    assert [p.stem for p in NOTEBOOKS] == list(EXPECTED)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_notebook_is_valid_and_has_no_outputs(path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "a notebook without code"
    assert all(not c.outputs and c.execution_count is None for c in code), (
        "clear the outputs before committing"
    )
    assert any(c.cell_type == "markdown" and "eq" in c.source for c in nb.cells)


@pytest.mark.notebooks
def test_kernel_imports_the_same_hrica_from_a_temporary_directory(tmp_path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    pytest.importorskip("nbclient")
    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_code_cell(
                "import os, sys, hrica\n"
                "print(sys.executable)\nprint(hrica.__file__)\nprint(os.getcwd())"
            )
        ]
    )
    nb, work = _execute(nb, tmp_path)
    exe, module, cwd = _outputs_text(nb.cells[0]).split()
    assert Path(exe).resolve() == Path(sys.executable).resolve()
    assert Path(module).resolve() == Path(hrica.__file__).resolve()
    assert Path(cwd).resolve() == work.resolve()


@pytest.mark.notebooks
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_top_to_bottom(path: Path, tmp_path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    nb, _ = _execute(nb, tmp_path)
    elapsed = time.perf_counter() - start
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors
    print(f"{path.name}: {elapsed:.1f} s")
    keep = os.environ.get("HRICA_NOTEBOOK_OUTPUT_DIR")
    if keep:  # keep the executed notebook (with its outputs) for a look
        Path(keep).mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, Path(keep) / path.name)


# ------------------------------------------------------------------ hrica.viz.notebook helper
def test_iframe_html_escapes_the_page_into_srcdoc() -> None:
    from hrica.viz.notebook import iframe_html

    page = '<html><body><p class="x">a & b</p></body></html>'
    out = iframe_html(page, height=300)
    assert "height: 300px" in out
    assert 'srcdoc="&lt;html&gt;&lt;body&gt;&lt;p class=&quot;x&quot;&gt;a &amp; b' in out
    assert '<p class="x">' not in out  # nothing of the page leaks into the outer document
    assert 'src="http://127.0.0.1:7000/static/"' in iframe_html(url="http://127.0.0.1:7000/static/")


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"page": "<p/>", "url": "http://x"}, {"page": "  "}, {"page": "<p/>", "height": 0}],
)
def test_iframe_html_rejects_bad_arguments(kwargs: dict) -> None:
    from hrica.viz.notebook import iframe_html

    with pytest.raises(InvalidParameterError):
        iframe_html(**kwargs)


def test_notebook_view_embeds_a_saved_page_and_rejects_other_sources(tmp_path: Path) -> None:
    pytest.importorskip("IPython")
    from hrica.viz.notebook import notebook_view

    page = tmp_path / "run.html"
    page.write_text("<html><body>recorded run</body></html>", encoding="utf-8")
    html = notebook_view(page, height=200).data
    assert "srcdoc=" in html and "recorded run" in html and "height: 200px" in html
    with pytest.raises(InvalidParameterError, match="no recording"):
        notebook_view(tmp_path / "missing.html")
    with pytest.raises(InvalidParameterError, match="pass a Path"):
        notebook_view("run.html")
    with pytest.raises(InvalidParameterError, match="live=True"):
        notebook_view(page, live=True)
    with pytest.raises(InvalidParameterError, match="source must be"):
        notebook_view(42)


def test_notebook_view_of_a_live_view_is_its_scene_or_its_url(dia10_left) -> None:
    pytest.importorskip("IPython")
    from hrica.viz import LiveView, ViewerError
    from hrica.viz.notebook import notebook_view

    with LiveView(dia10_left) as view:
        snapshot = notebook_view(view).data
        live = notebook_view(view, live=True).data
        url = view.url
    assert "srcdoc=" in snapshot and len(snapshot) > 100_000  # the viewer script and scene
    assert f'src="{url}"' in live
    with pytest.raises(ViewerError, match="closed"):
        notebook_view(view)
