"""Shared fixtures: a tiny real SUMO recording (the simulator's ``ci`` preset), built once."""
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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

