"""Shared fixtures: a tiny real SUMO recording (the simulator's ``ci`` preset), built once; the
shipped trained model (a missing one fails the tests that need it).

Skips: every skipped test is listed at the end of the run with its reason, and a skip that
``allowed_skips.txt`` does not list (test file and reason) fails the run."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tgn_ros.paths import DEFAULT_MODEL, package_data_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ALLOWED_SKIPS = Path(__file__).with_name("allowed_skips.txt")
_SKIPS = []  # (test id, reason) of every skip of this run


def allowed_skips():
    """{(test file name, skip reason): why it may skip} from ``allowed_skips.txt``."""
    out = {}
    for line in ALLOWED_SKIPS.read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            file, reason, why = (part.strip() for part in line.split("|", 2))
            out[(file, reason)] = why
    return out


def _skip_reason(report) -> str:
    """The reason of a skipped test or collector report (longrepr (path, line, "Skipped: why"))."""
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    return reason[len("Skipped: "):] if reason.startswith("Skipped: ") else reason


def pytest_runtest_logreport(report):
    if report.skipped:  # an expected failure (xfail) counts as a skip, its reason "xfail: why"
        reason = f"xfail: {report.wasxfail}" if hasattr(report, "wasxfail") else _skip_reason(report)
        _SKIPS.append((report.nodeid, reason))


def pytest_collectreport(report):
    if report.skipped:  # a module-level skip
        _SKIPS.append((report.nodeid, _skip_reason(report)))


def _unexpected(skips, allowed):
    return [(nodeid, reason) for nodeid, reason in skips if (Path(nodeid.split("::")[0]).name, reason) not in allowed]


def pytest_sessionfinish(session, exitstatus):
    if _unexpected(_SKIPS, allowed_skips()) and exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter):
    if not _SKIPS:
        return
    allowed = allowed_skips()
    unexpected = _unexpected(_SKIPS, allowed)
    terminalreporter.section(f"skipped tests: {len(_SKIPS)}, {len(unexpected)} not in {ALLOWED_SKIPS.name}")
    for nodeid, reason in _SKIPS:
        why = allowed.get((Path(nodeid.split("::")[0]).name, reason))
        terminalreporter.line(f"{'allowed' if why else 'NOT ALLOWED'}: {nodeid}: {reason}" + (f" ({why})" if why else ""))
    if unexpected:
        terminalreporter.line(f"{len(unexpected)} skip(s) not in {ALLOWED_SKIPS}: the run fails", red=True)


@pytest.fixture(scope="session")
def ci_sim_dir(tmp_path_factory):
    """Folder with the ``ci`` preset's bag, map and info (a few seconds of SUMO)."""
    out = tmp_path_factory.mktemp("sim_ci")
    proc = subprocess.run([sys.executable, "-m", "tgn_ros.cli", "simulate", "--preset", "ci", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.fixture(scope="session")
def ci_bag(ci_sim_dir):
    bags = sorted(ci_sim_dir.rglob("*.mcap"))
    assert bags, "simulate --preset ci wrote no bag"
    return bags[0]



@pytest.fixture(scope="session")
def shipped_model():
    """Path of the shipped trained model (``tgn_ros/data/model.pt``); the package ships it, so a
    missing file fails the test (never a skip)."""
    path = package_data_path(DEFAULT_MODEL)
    assert os.path.isfile(path), f"{path} is missing: the trained shipped model is part of the package (make model)"
    return path
