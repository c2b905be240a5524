"""Showing a MeshCat scene inside a Jupyter notebook cell.

Two ways, as in MeshCat's own ``Visualizer.jupyter_cell`` / ``render_static``:

* a **snapshot** (default): the scene's standalone HTML (:meth:`LiveView.static_html`, or a
  page saved by :meth:`Recorder.save_html`) goes into an ``<iframe srcdoc=...>``. It needs no
  server, survives the kernel and stays in the saved notebook (about 1 MB of viewer script
  plus the scene);
* **live**: an ``<iframe src=...>`` pointing at the view's MeshCat server
  (:attr:`LiveView.url`, loopback by default), which keeps updating while the control loop
  runs, but only while the kernel lives and only in a browser on the machine (or network) the
  server listens on.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any

from ..exceptions import InvalidParameterError
from .server import ViewerError

__all__ = ["iframe_html", "notebook_view"]


def iframe_html(page: str | None = None, *, url: str | None = None, height: int = 480) -> str:
    """The HTML of a resizable ``<div>`` holding an iframe that shows ``page`` or ``url``.

    Args:
        page: A whole HTML document, embedded with ``srcdoc`` (HTML-escaped).
        url: An address, embedded with ``src``. Give exactly one of ``page`` and ``url``.
        height: Height of the frame [px] (positive integer).

    Raises:
        InvalidParameterError: Neither or both of ``page`` and ``url``, an empty one, or a
            bad height.
    """
    if (page is None) == (url is None):
        raise InvalidParameterError("give exactly one of page (an HTML document) and url")
    if isinstance(height, bool) or not isinstance(height, int) or height < 1:
        raise InvalidParameterError(f"height must be a positive integer [px], got {height!r}")
    if page is not None:
        if not isinstance(page, str) or not page.strip():
            raise InvalidParameterError("page must be a non-empty HTML string")
        attr = f'srcdoc="{html.escape(page, quote=True)}"'
    else:
        if not isinstance(url, str) or not url.strip():
            raise InvalidParameterError(f"url must be a non-empty string, got {url!r}")
        attr = f'src="{html.escape(url, quote=True)}"'
    return (
        f'<div style="height: {height}px; width: 100%; overflow: hidden; resize: both">'
        f'<iframe {attr} style="width: 100%; height: 100%; border: none"></iframe></div>'
    )


def notebook_view(source: Any, *, height: int = 480, live: bool = False) -> Any:
    """An ``IPython.display.HTML`` object showing a MeshCat scene in a notebook cell.

    Args:
        source: A :class:`~hrica.viz.LiveView` (its current scene, or with ``live`` its
            server), an :class:`~hrica.viz.ExperimentView` (its live view), a
            :class:`~hrica.viz.RecordingInfo` or the path of a saved recording (the animated
            page), or an HTML document as a string.
        height: Height of the frame [px].
        live: Point the frame at the running server instead of embedding a snapshot (only
            for views; the page then needs the kernel and a browser that reaches the server).

    Raises:
        ViewerError: IPython is not installed (``pip install ipython``), or a snapshot of a
            closed view was asked for.
        InvalidParameterError: An unsupported source, a missing file, or ``live`` for
            something that is not a running view.
    """
    try:
        from IPython.display import HTML
    except ImportError as exc:
        raise ViewerError(
            "showing a view in a notebook needs IPython: pip install ipython"
        ) from exc
    from .experiment_view import ExperimentView
    from .live_view import LiveView
    from .recorder import RecordingInfo

    if isinstance(source, ExperimentView):
        if source.view is None:
            raise InvalidParameterError("this ExperimentView has no live view (live=False)")
        source = source.view
    if isinstance(source, LiveView):
        if live:  # the frame stays empty once the view's server is stopped
            return HTML(iframe_html(url=source.url, height=height))
        # in the view's drawing worker, in order after the frames handed to it; a closed
        # view raises ViewerError
        return HTML(iframe_html(source.static_html(), height=height))
    if live:
        raise InvalidParameterError(
            f"live=True needs a LiveView or ExperimentView, got {type(source).__name__}"
        )
    if isinstance(source, RecordingInfo):
        source = source.path
    if isinstance(source, os.PathLike):
        path = Path(source)
        if not path.is_file():
            raise InvalidParameterError(f"no recording at {path}")
        return HTML(iframe_html(path.read_text(encoding="utf-8"), height=height))
    if isinstance(source, str):
        if "<" not in source:
            raise InvalidParameterError(
                f"a string source must be an HTML document; for a file pass a Path: {source!r}"
            )
        return HTML(iframe_html(source, height=height))
    raise InvalidParameterError(
        "source must be a LiveView, an ExperimentView, a RecordingInfo, a path to a saved "
        f"recording or an HTML string, got {type(source).__name__}"
    )
