"""tgn_ros.ros.allocator: glibc's malloc thresholds are raised unless the user set glibc's own
environment variables (each case in a fresh interpreter: the setting is process-wide)."""
import os
import platform
import subprocess
import sys

import pytest

CODE = "from tgn_ros.ros.allocator import keep_freed_memory; print(keep_freed_memory())"


def _run(env_extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env.update(env_extra)
    return subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True,
                          timeout=60).stdout.strip()


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_applied_on_glibc():
    assert _run({}) == "True"


@pytest.mark.parametrize("var", ["MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"])
def test_user_environment_wins(var):
    assert _run({var: "131072"}) == "False"
