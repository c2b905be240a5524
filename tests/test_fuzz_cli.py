"""Fuzzing the command line's arguments: every argv either stops with a message (argparse,
exit 2) or parses to values a run can use; every output path is refused before the run, or
can really be written."""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import pytest
from fuzz_support import TALLY, emit, outcome
from hypothesis import given, settings
from hypothesis import strategies as st

from hrica._cli_checks import check_output_paths
from hrica.cli import build_parser

AREAS = ("cli parse", "cli output paths")

NUMBERS = ["0", "0.001", "0.02", "1", "2", "-1", "inf", "-inf", "nan", "1e308", "abc", "", "0.5"]
PATHS = ["out.json", "afile/x.json", "afile", "new/deep/x.json", ".", "/proc/hrica/x.json",
         "ro_parent/afile/y", "new_dir"]  # fmt: skip


@pytest.fixture(scope="module", autouse=True)
def _tally(request):
    yield
    emit(request, AREAS)


@pytest.fixture(scope="module")
def parser():
    return build_parser()


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    (d / "afile").write_text("a file, not a folder")
    (d / "ro_parent").mkdir()
    (d / "ro_parent" / "afile").write_text("x")
    return d


def _argv(draw_cmd, opts):
    return [*draw_cmd, *[x for pair in opts for x in pair]]


COMMAND = st.sampled_from([["experiment", "1"], ["experiment", "2"], ["experiment", "3"],
                           ["soak"], ["demo"]])  # fmt: skip
OPTION = st.one_of(
    st.tuples(st.sampled_from(["--duration", "--fault-probability", "--scenarios", "--seed"]),
              st.sampled_from(NUMBERS)),
    st.tuples(st.sampled_from(["--json", "--plot", "--record", "--safety-log", "--log-dir",
                               "--out"]), st.sampled_from(PATHS)),
    st.tuples(st.sampled_from(["--robot"]), st.sampled_from(["dia10_left", "panda", "nope"])),
)  # fmt: skip


@settings(max_examples=3 * settings().max_examples)
@given(COMMAND, st.lists(OPTION, max_size=4))
def test_fuzz_cli_arguments_parse_to_usable_values_or_stop_with_a_message(
    parser, root, command, opts
):
    opts = [(o, str(root / v) if v in PATHS else v) for o, v in opts]  # absolute stay absolute
    argv = _argv(command, opts)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            args = parser.parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2 and "error:" in err.getvalue()
        TALLY["cli parse", "argparse error (exit 2)"] += 1
        return
    outcome("cli parse", lambda: args)
    d = getattr(args, "duration", None)
    assert d is None or (math.isfinite(d) and d > 0)
    p = getattr(args, "fault_probability", 0.5)
    assert 0.0 <= p <= 1.0
    assert getattr(args, "scenarios", 1) >= 1
    kind, _ = outcome("cli output paths", lambda: check_output_paths(args))
    if kind == "ok":  # the check said yes: every output can really be written
        for dest in ("json", "record", "safety_log"):
            v = getattr(args, dest, None)
            if v is not None:
                Path(v).parent.mkdir(parents=True, exist_ok=True)
                Path(v).write_text("{}")
                Path(v).unlink()
        for dest in ("plot", "log_dir", "out"):
            v = getattr(args, dest, None)
            if v is not None:
                Path(v).mkdir(parents=True, exist_ok=True)
                (Path(v) / "probe").write_text("x")
                (Path(v) / "probe").unlink()
    else:
        assert kind == "InvalidParameterError"
