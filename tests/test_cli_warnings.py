"""hrica's warnings share one root, and the ``hrica`` command prints them as one line."""

from __future__ import annotations

import argparse
import sys
import warnings

import hrica
import hrica.cli as cli
from hrica.perception import UnseenSpaceWarning
from hrica.perception.plausibility import DepthPlausibilityWarning


def test_every_hrica_warning_derives_from_the_one_root():
    assert issubclass(UnseenSpaceWarning, hrica.HricaWarning)
    assert issubclass(DepthPlausibilityWarning, hrica.HricaWarning)
    assert issubclass(hrica.HricaWarning, UserWarning)


def test_the_command_prints_hricas_warnings_as_one_line_and_restores_the_format(
    monkeypatch, capsys
):
    def command(_args):
        warnings.warn("part of d_i is unseen", UnseenSpaceWarning, stacklevel=1)
        warnings.warn("a numpy matter", RuntimeWarning, stacklevel=1)
        return 0

    parser = argparse.ArgumentParser()
    parser.set_defaults(func=command)
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    before = warnings.formatwarning
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        # as Python shows a warning outside pytest's capture: formatwarning to stderr
        warnings.showwarning = lambda m, c, f, n, file=None, line=None: sys.stderr.write(
            warnings.formatwarning(m, c, f, n, line)
        )
        assert cli.main([]) == 0
    err = capsys.readouterr().err
    assert "hrica: warning: part of d_i is unseen\n" in err
    assert "warnings.warn(" not in err.split("hrica: warning:")[1].split("RuntimeWarning")[0]
    assert "RuntimeWarning: a numpy matter" in err  # others keep Python's format
    assert warnings.formatwarning is before
