"""Entry point of the drawing worker started by :class:`hrica.viz.background.DrawingWorker`.

Run as ``python -m hrica.viz._worker_main FD`` with FD the worker's end of a socket pair.
"""

from __future__ import annotations

import sys

from hrica.viz.background import serve

if __name__ == "__main__":
    serve(int(sys.argv[1]))
