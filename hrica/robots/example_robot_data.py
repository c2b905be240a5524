"""Locate the robots of the ``example-robot-data`` package (it ships data, no Python module)."""

from __future__ import annotations

import importlib.metadata
from functools import lru_cache
from pathlib import Path

from ..exceptions import ModelLoadError

__all__ = ["example_robot_data_share"]


@lru_cache(maxsize=1)
def example_robot_data_share() -> Path:
    """Return the ``share`` folder that holds ``example-robot-data/robots/...``.

    It is the ``package_dirs`` for Pinocchio's URDF parser, since the URDFs refer to their
    meshes as ``package://example-robot-data/robots/...``. Found through the installed
    distribution's file list, never through a hard-coded path.

    Raises:
        ModelLoadError: The package is not installed or its layout is not the expected one.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ModelLoadError(
            "example-robot-data is not installed; install it with `pip install example-robot-data`"
        ) from exc
    for f in dist.files or []:
        if str(f).replace("\\", "/").endswith("share/example-robot-data/package.xml"):
            return Path(str(dist.locate_file(f))).parent.parent
    raise ModelLoadError(
        "example-robot-data is installed but its share/example-robot-data/package.xml was not "
        "found; reinstall it with `pip install --force-reinstall example-robot-data`"
    )
