"""Every flight record opened is closed when opening the next one fails.

``companion simulate`` and ``companion run`` open the tlog, then the decision
log (in ``Records.attach``), and ``run`` its link before both: a failure while
opening a later one (here a path that is a directory) must close the earlier
ones, not leave them to the garbage collector (a ``ResourceWarning``: an unclosed
file or socket). ``companion run`` opens a real UDP socket on 127.0.0.1 and fails
before its first step.
"""

import contextlib
import gc
import os
import warnings
from pathlib import Path

import pytest

from companion.cli import main
from companion.config import Config
from companion.link.record import TimeBase
from companion.mission.scenario import load_scenario
from companion.records.decisions import DecisionLog
from companion.simulate import run_simulation

SCENARIO = Path(__file__).resolve().parents[2] / "configs" / "scenarios" / "paper-fig13.toml"


@contextlib.contextmanager
def _unclosed():
    """Collects the ResourceWarnings (unclosed files and sockets) raised inside."""
    found: list[str] = []
    gc.collect()  # what earlier tests left is not ours
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        yield found
        gc.collect()
    found += [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)]


def _open_under(folder: Path) -> list[str]:
    """The files under ``folder`` this process holds open (Linux: /proc/self/fd)."""
    fds = Path("/proc/self/fd")
    if not fds.is_dir():
        pytest.skip("needs /proc/self/fd")
    held = []
    for fd in fds.iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith(str(folder)):
                held.append(target)
    return held


def test_simulate_closes_the_tlog_when_the_decision_log_cannot_open(tmp_path):
    tlog, decisions = tmp_path / "sim.tlog", tmp_path / "a-directory"
    decisions.mkdir()
    with _unclosed() as found:
        try:
            run_simulation(load_scenario(SCENARIO), Config(), tlog=tlog, decisions=decisions)
        except IsADirectoryError as exc:
            assert exc.filename == str(decisions)
        else:
            pytest.fail("a decision log path that is a directory did not raise")
    assert tlog.exists()  # it was opened before the decision log failed
    assert _open_under(tmp_path) == []
    assert found == []


@pytest.mark.parametrize("which", ["tlog", "decisions"])
def test_run_closes_the_link_and_records_when_a_record_cannot_open(tmp_path, capsys, which):
    paths = {"tlog": tmp_path / "run.tlog", "decisions": tmp_path / "run.jsonl"}
    paths[which].mkdir()
    with _unclosed() as found:
        code = main(
            [
                "run", "--connect", "udpin:127.0.0.1:0", "--duration-s", "5",
                "--tlog", str(paths["tlog"]), "--decisions", str(paths["decisions"]),
            ]
        )  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert f"companion run: error: {paths[which]}" in err and "directory" in err
    assert _open_under(tmp_path) == []
    assert found == []


def test_a_decision_log_whose_header_fails_closes_its_file(tmp_path):
    path = tmp_path / "d.jsonl"
    with _unclosed() as found, pytest.raises(TypeError):
        DecisionLog(
            path,
            config=Config(),
            avoidance="hybrid",
            engage=True,
            start_s=0.0,
            time_base=TimeBase.lockstep(),
            header={"not json": object()},
        )
    assert _open_under(tmp_path) == []
    assert found == []
