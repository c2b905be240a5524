"""``python -m hrica`` is the ``hrica`` command."""

from .cli import main

raise SystemExit(main())
