"""The command line refuses what no run can use before it starts, and never loses a result
to a later step (issue 14, cases 3–5); progress output without a terminal has no redraws."""

from __future__ import annotations

import io
import json
import os
import re

import pytest

import hrica
from hrica._progress import Progress
from hrica.cli import build_parser, main

FAST = ["--duration", "0.02", "--no-human", "--quiet"]  # 10 control cycles


@pytest.fixture()
def a_file(tmp_path):
    f = tmp_path / "so.txt"
    f.write_text("not a folder")
    return f


@pytest.mark.parametrize(
    "argv, what",
    [
        (lambda f: ["experiment", "1", "--json", str(f / "x.json")], "so.txt is a file"),
        (lambda f: ["experiment", "1", "--plot", str(f)], "--plot .*is a file"),
        (lambda f: ["experiment", "1", "--record", str(f / "r.html")], "--record"),
        (lambda f: ["experiment", "1", "--safety-log", str(f.parent)], "is a folder"),
        (lambda f: ["soak", "--json", str(f / "s.json")], "--json"),
        (lambda f: ["soak", "--log-dir", str(f / "logs")], "--log-dir"),
        (lambda f: ["demo", "--out", str(f)], "--out"),
        (lambda f: ["experiment", "1", "--json", "/proc/hrica/x.json"], "cannot write"),
    ],
)
def test_an_output_path_that_cannot_be_written_is_refused_before_the_run(
    a_file, capsys, monkeypatch, argv, what
):
    def no_run(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr("hrica.experiments.run_experiment", no_run)
    monkeypatch.setattr("hrica.cluster.soak.run_soak_parallel", no_run)
    assert main(argv(a_file)) == 2
    err = capsys.readouterr().err
    assert err.startswith("hrica: error:") and re.search(what, err)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused_before_the_run(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["experiment", "1", *FAST, "--json", str(ro / "x.json")]) == 2
    finally:
        ro.chmod(0o755)
    assert "not writable" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, what",
    [
        (["experiment", "1", "--duration", "inf"], "finite time > 0"),
        (["experiment", "1", "--duration", "nan"], "finite time > 0"),
        (["experiment", "1", "--duration", "-1"], "finite time > 0"),
        (["soak", "--fault-probability", "2"], r"probability in \[0, 1\]"),
        (["soak", "--fault-probability", "-1"], r"probability in \[0, 1\]"),
        (["soak", "--scenarios", "0"], "≥ 1"),
    ],
)
def test_an_argument_out_of_range_is_an_argparse_error(capsys, argv, what):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert re.search(what, capsys.readouterr().err)


def test_a_duration_shorter_than_one_control_period_says_the_shortest(capsys):
    assert main(["experiment", "1", "--duration", "0.001", "--no-human", "--quiet"]) == 2
    assert "shorter than one control period (0.002 s" in capsys.readouterr().err


def test_the_result_is_printed_and_written_before_the_figures_fail(tmp_path, capsys, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("no display")

    monkeypatch.setattr("hrica.experiments.plots.write_plots", broken)
    out = tmp_path / "r.json"
    code = main(["experiment", "1", *FAST, "--json", str(out), "--plot", str(tmp_path / "f")])
    cap = capsys.readouterr()
    assert code == 1 and "figures failed: RuntimeError: no display" in cap.err
    doc = json.loads(cap.out)
    assert doc["metrics"]["cycles"] == 10
    assert json.loads(out.read_text()) == doc


def test_help_shows_the_defaults_and_the_robot_names():
    sub = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    text = sub["experiment"].format_help()
    for name in hrica.available_robots():
        assert name in text
    assert "(default: 0)" in text  # --seed
    soak = sub["soak"].format_help()
    assert "(default: 0.5)" in soak and "(default: 200)" in soak


class _Pipe(io.StringIO):
    def isatty(self) -> bool:
        return False


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_without_a_terminal_writes_one_line_per_ten_percent():
    s = _Pipe()
    with Progress(1000, "experiment 1", enabled=True, stream=s) as bar:
        for k in range(1001):
            bar.update(k)
    text = s.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert [int(x.split()[2].rstrip("%")) for x in lines] == list(range(10, 101, 10))


def test_progress_on_a_terminal_redraws_in_place():
    s = _Tty()
    with Progress(10, "soak", stream=s) as bar:
        bar.update(5)
    assert s.getvalue().startswith("\rsoak [") and s.getvalue().endswith("\n")
    assert Progress(10, stream=_Pipe()).enabled is False  # default: only on a terminal


def test_demo_says_which_of_the_four_runs_it_is(tmp_path, capsys, monkeypatch):
    import hrica.experiments.plots as plots

    monkeypatch.setattr(plots, "write_plots", lambda *a, **k: [])
    assert main(["demo", *FAST, "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert [f"run {k} of 4" in err for k in (1, 2, 3, 4)] == [True] * 4
