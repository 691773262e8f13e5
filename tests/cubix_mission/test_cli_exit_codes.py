"""Exit code 2 means bad input only: a failure of the run itself is 1."""

from __future__ import annotations

import pytest

from cubix_mission import cli
from cubix_mission.errors import ConfigError, LogError, SafetyStop, SolverError


@pytest.mark.parametrize(
    "error,code",
    [
        (ConfigError("bad gain"), 2),
        (LogError("refusing to overwrite existing log"), 2),
        (SolverError("OSQP failed"), 1),
        (SafetyStop("stopped"), 1),
    ],
)
def test_escaping_errors_map_to_exit_codes(monkeypatch, capsys, error, code):
    def fail(*_args):
        raise error

    monkeypatch.setattr(cli, "_check", fail)
    assert cli.main(["check", "missions/frame_8wire.yaml"]) == code
    assert f"error: {error}" in capsys.readouterr().err


def test_python_dash_m_is_the_command(monkeypatch, capsys):
    """``python -m cubix_mission check`` is ``cubix-mission check``: same exit code for
    a broken mission (2), and the error names the file."""
    import runpy

    monkeypatch.setattr("sys.argv", ["cubix_mission", "check", "no/such/mission.yaml"])
    with pytest.raises(SystemExit) as e:
        runpy.run_module("cubix_mission", run_name="__main__")
    assert e.value.code == 2
    assert "no/such/mission.yaml" in capsys.readouterr().err


def test_a_stop_signal_during_an_import_is_kept_until_the_import_is_done(tmp_path, monkeypatch):
    """Raised in the middle of an import, the start-up's stop could interrupt an
    extension module's initialisation (a SIGINT 0.3 s into the start-up ended in a
    segmentation fault): inside an import it is kept, the import completes, and the
    next check ends the command as before."""
    import importlib
    import os
    import signal
    import sys

    from cubix_mission import stop_signals

    (tmp_path / "signalled_module.py").write_text(
        "import os, signal\nos.kill(os.getpid(), signal.SIGINT)\nDONE = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    previous = signal.signal(signal.SIGINT, stop_signals.startup_signal)
    try:
        module = importlib.import_module("signalled_module")
        assert module.DONE  # the import ran to its end
        with pytest.raises(stop_signals.StartupInterrupted, match="SIGINT"):
            stop_signals.raise_if_stopped()
        stop_signals.raise_if_stopped()  # taken once
        with pytest.raises(stop_signals.StartupInterrupted):  # outside an import: at once
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.modules.pop("signalled_module", None)
