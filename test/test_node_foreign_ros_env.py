"""tgn_node starts whatever ROS environment its parent process has: started from a process of
another Python environment with the ROS 2 wheels (the wheels' bootstrap marked done, that
environment's ``LD_LIBRARY_PATH``), it re-runs the bootstrap with this environment's library
folders (``msg_adapters.ros_libraries``) and loads the vendored ``autoware_perception_msgs``."""
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from msg_adapters.ros_libraries import BOOTSTRAP_MARK, REEXEC_MARK, library_folders, missing_folders
from node_helpers import ROOT, domain_for_test, make_map, make_model


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("foreign_env")
    return make_model(d), make_map(d)


def test_library_folders_are_the_prefix_lib_and_the_wheels_libs_folders():
    folders = library_folders()
    assert folders[0] == os.path.join(sys.prefix, "lib")
    assert os.path.isfile(os.path.join(folders[0], "libautoware_perception_msgs__rosidl_typesupport_c.so"))
    libs = [os.path.basename(f) for f in folders[1:]]
    assert libs and all(n.startswith("ros_") and n.endswith(".libs") for n in libs)
    assert "ros_rclpy.libs" in libs


def test_missing_folders_compares_real_paths(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (tmp_path / "link").symlink_to(a)
    assert missing_folders([str(a), str(b)], f"{tmp_path / 'link'}{os.pathsep}/elsewhere") == [str(b)]
    assert missing_folders([str(a)], "") == [str(a)]


def _foreign_prefix(root):
    """Another environment's library folders: this one's ROS libraries without the vendored
    interface packages (the parent's venv has the ROS wheels, not autoware_perception_msgs)."""
    lib = root / "lib"
    lib.mkdir()
    for name in os.listdir(library_folders()[0]):
        if name.startswith("lib") and ".so" in name and not name.startswith("libautoware"):
            (lib / name).symlink_to(os.path.join(library_folders()[0], name))
    folders = [str(lib)]
    for folder in library_folders()[1:]:
        copy = root / os.path.basename(folder)
        copy.mkdir()
        for name in os.listdir(folder):
            (copy / name).symlink_to(os.path.join(folder, name))
        folders.append(str(copy))
    return os.pathsep.join(folders)


def _wait_for(proc, lines, text, timeout):
    """Wait until a stderr line holds ``text``; fails with the output when the process ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(text in l for l in lines):
            return
        if proc.poll() is not None:
            time.sleep(0.2)  # the reader thread takes the last lines
            pytest.fail(f"tgn_node exited ({proc.returncode}) before starting:\n" + "".join(lines)[-3000:])
        time.sleep(0.05)
    pytest.fail(f"no {text!r} within {timeout} s:\n" + "".join(lines)[-3000:])


@pytest.mark.parametrize("parent", ["another_venv", "empty"])
def test_tgn_node_starts_under_a_foreign_ros_wheels_environment(files, tmp_path, parent):
    model, map_path = files
    foreign = _foreign_prefix(tmp_path) if parent == "another_venv" else str(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != REEXEC_MARK}
    env.update({BOOTSTRAP_MARK: "1", "LD_LIBRARY_PATH": foreign, "PYTHONUNBUFFERED": "1",
                "ROS_DOMAIN_ID": str(domain_for_test(61 + (parent == "empty")))})
    proc = subprocess.Popen(
        [sys.executable, "-m", "tgn_ros.ros", "--ros-args", "-p", "objects_type:=autoware",
         "-p", "lights_type:=autoware", "-p", f"model_path:={model}", "-p", f"map_path:={map_path}"],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        _wait_for(proc, lines, "objects as autoware", timeout=90.0)
        # the same process (re-executed in place) with this environment's folders in front
        with open(f"/proc/{proc.pid}/environ", "rb") as f:
            child_env = dict(kv.split(b"=", 1) for kv in f.read().split(b"\0") if b"=" in kv)
        path = child_env[b"LD_LIBRARY_PATH"].decode().split(os.pathsep)
        ours = library_folders()
        assert path[:len(ours)] == ours and path[len(ours):] == foreign.split(os.pathsep)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=20.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(timeout=5.0)
    err = "".join(lines)
    assert rc == 0 and "Traceback" not in err and "UnsupportedTypeSupport" not in err, err[-3000:]


def test_re_executes_only_when_a_folder_is_missing(tmp_path):
    """``ensure_library_path`` in a fresh interpreter: with this environment's folders on the
    path it keeps its LD_LIBRARY_PATH; with one missing it comes back re-executed, the folders in
    front of the inherited entry and the re-execution marked."""
    code = ("import os; from msg_adapters.ros_libraries import ensure_library_path; ensure_library_path(); "
            "print(os.environ['LD_LIBRARY_PATH'], os.environ.get('_TGN_ROS_LIBRARY_PATH', '-'))")
    base = {k: v for k, v in os.environ.items() if k != REEXEC_MARK}
    fixed = os.pathsep.join(library_folders() + [str(tmp_path)])
    for inherited, want in ((fixed, [fixed, "-"]), (str(tmp_path), [fixed, fixed])):
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(base, **{
            BOOTSTRAP_MARK: "1", "LD_LIBRARY_PATH": inherited}), capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr[-2000:]
        assert out.stdout.split() == want
