"""Checks of the command line's arguments before a run starts (internal).

* argparse types that refuse what no run can use with a message saying what is valid:
  :func:`duration` (finite, > 0 [s]), :func:`probability` ([0, 1]), :func:`count`;
* :func:`check_output_paths`: every output path (``--json``, ``--plot``, ``--record``,
  ``--safety-log``, ``--log-dir``, ``--out``) is creatable and writable *before* the run, so a
  20-second run is not thrown away at the end by a typo in a path;
* :class:`PostProcessing`: after the result is printed and written, each later step (the
  recording, the figures) runs on its own; a failure is reported and gives exit code 1,
  the result stays;
* :func:`write_json`: a result document into a file, its folder created;
* :func:`viewer`: the MeshCat view / HTML recording of ``--meshcat`` / ``--record``;
* :func:`finish_parser`: ``--help`` shows every default and the valid robot names.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

from .exceptions import InvalidParameterError

#: Output options that name a file, and those that name a folder (argparse ``dest`` names).
OUTPUT_FILES = ("json", "record", "safety_log")
OUTPUT_FOLDERS = ("plot", "log_dir", "out")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def duration(text: str) -> float:
    """A simulated duration [s]: finite and > 0."""
    v = _number(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite time > 0 [s], got {text}")
    return v


def probability(text: str) -> float:
    """A probability in [0, 1]."""
    v = _number(text)
    if not 0.0 <= v <= 1.0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text}")
    return v


def count(text: str) -> int:
    """An integer ≥ 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {v}")
    return v


def on_off(value: str | None) -> bool | None:
    """An ``off|on`` option as False / True; None (not given: the profile's default) stays."""
    return {"off": False, "on": True}.get(value)  # argparse's choices allow no other


def _option(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def _nearest_existing(p: Path) -> Path:
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _probe(folder: Path, what: str) -> None:
    """Create and remove a file in ``folder`` (os.access alone is wrong for root and for
    read-only mounts)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InvalidParameterError(f"{what}: the folder {folder} is not writable")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise InvalidParameterError(
            f"{what}: cannot write in the folder {folder} ({exc.strerror or exc})"
        ) from None


def check_output_file(path: str | os.PathLike, what: str) -> Path:
    """Refuse a file path that cannot be written (an existing folder, a parent that is a
    file, a folder without write permission); nothing is created."""
    p = Path(path)
    if p.is_dir():
        raise InvalidParameterError(f"{what} {p}: is a folder, give a file name")
    if p.exists() and not os.access(p, os.W_OK):
        raise InvalidParameterError(f"{what} {p}: the file exists and is not writable")
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise InvalidParameterError(f"{what} {p}: cannot create it, {base} is a file, not a folder")
    _probe(base, f"{what} {p}")
    return p


def check_output_folder(path: str | os.PathLike, what: str) -> Path:
    """Refuse a folder path that cannot be created or written; nothing is created."""
    p = Path(path)
    base = _nearest_existing(p)
    if not base.is_dir():
        where = "is a file" if base == p else f"cannot be created, {base} is a file"
        raise InvalidParameterError(f"{what} {p}: {where}, give a folder")
    _probe(base, f"{what} {p}")
    return p


def write_json(path: str | os.PathLike, doc: object, indent: int = 2) -> Path:
    """Write ``doc`` as JSON (and a newline) to ``path``, creating its folder."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(doc, indent=indent) + "\n")
    return p


def check_output_paths(args: argparse.Namespace) -> None:
    """Check every output option of ``args`` that is set (see :data:`OUTPUT_FILES`,
    :data:`OUTPUT_FOLDERS`) before anything runs.

    Raises:
        InvalidParameterError: the option, the path and why it cannot be written.
    """
    for dest in OUTPUT_FILES:
        value = getattr(args, dest, None)
        if value is not None:
            check_output_file(value, _option(dest))
    for dest in OUTPUT_FOLDERS:
        value = getattr(args, dest, None)
        if value is not None:
            check_output_folder(value, _option(dest))


class PostProcessing:
    """Steps after the result is out; a failing step is reported, the others still run.

    ``with post.step("figures"): ...``; :meth:`exit_code` is 1 if any step failed.
    """

    def __init__(self) -> None:
        self.failed: list[str] = []

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        try:
            yield
        except Exception as exc:  # the result is out already: report, go on
            self.failed.append(name)
            print(f"hrica: {name} failed: {type(exc).__name__}: {exc}", file=sys.stderr)

    def exit_code(self) -> int:
        return 1 if self.failed else 0


@contextmanager
def viewer(
    robot: Callable[[], Any], live: bool, record: Any, post: PostProcessing | None = None, **kw: Any
) -> Iterator[Any]:
    """The :class:`~hrica.viz.ExperimentView` of ``--meshcat`` / ``--record`` (None without
    either) on ``robot()``: its URL printed, closed at the end and the recording's size printed
    (with ``post``: as the post-processing step ``recording``)."""
    if not (live or record):
        yield None
        return
    from .viz import ExperimentView

    view = ExperimentView(robot(), live=live, record=record, **kw)
    if view.url:
        print(f"MeshCat live view: {view.url}", file=sys.stderr, flush=True)
    try:
        yield view
    finally:
        with post.step("recording") if post is not None else nullcontext():
            info = view.close()
            if info is not None:
                print(f"recording: {info.path} ({info.size / 1e6:.1f} MB)", file=sys.stderr)


class _Formatter(argparse.HelpFormatter):
    """Shows ``(default: X)`` after every option that has a default and does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            "default" not in text
            and action.default is not None
            and action.default is not False  # store_true flags
            and action.default != argparse.SUPPRESS
            and action.option_strings
        ):
            text += " (default: %(default)s)"
        return text


def finish_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Defaults in every sub-command's ``--help``, and the robot names in ``--robot``'s."""
    robots = None
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.formatter_class = _Formatter
                for a in sub._actions:
                    if a.dest == "robot" and a.option_strings:
                        if robots is None:
                            from .robots import available_robots

                            robots = ", ".join(available_robots())
                        a.help = f"{a.help}; one of: {robots}"
    return parser
