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
