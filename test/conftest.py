"""Shared fixtures: a tiny real SUMO recording (the simulator's ``ci`` preset), built once; the
shipped trained model (a missing one fails the tests that need it)."""
import os
import subprocess
import sys

import pytest

from tgn_ros.paths import DEFAULT_MODEL, package_data_path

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



@pytest.fixture(scope="session")
def shipped_model():
    """Path of the shipped trained model (``tgn_ros/data/model.pt``); the package ships it, so a
    missing file fails the test (never a skip)."""
    path = package_data_path(DEFAULT_MODEL)
    assert os.path.isfile(path), f"{path} is missing: the trained shipped model is part of the package (make model)"
    return path
