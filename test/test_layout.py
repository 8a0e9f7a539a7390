"""Package layout rules: ROS imports only where allowed; colcon builds an installable package."""
import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROS_MODULES = {
    "rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "visualization_msgs", "trajectory_msgs",
    "diagnostic_msgs", "builtin_interfaces", "rosgraph_msgs", "sensor_msgs", "rosidl_runtime_py",
    "rosidl_parser", "rcl_interfaces", "std_srvs", "autoware_perception_msgs", "unique_identifier_msgs",
}
# the ROS wiring, the ROS package tgn_ros.ros.*: the node, its simulated-time harness (replay,
# benchmarks, tests) and the latency probe
NODE_PACKAGE = ROOT / "tgn_ros" / "ros"
RCLPY_MODULES = set(NODE_PACKAGE.rglob("*.py"))


def _imported_roots(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0], node.lineno


def test_only_msg_adapters_and_node_import_ros():
    """rclpy only in tgn_ros.ros.*, ROS message packages only in msg_adapters/."""
    assert (NODE_PACKAGE / "__init__.py") in RCLPY_MODULES
    offenders = []
    for path in sorted((ROOT / "tgn_ros").rglob("*.py")):
        for mod, line in _imported_roots(path):
            if mod in ROS_MODULES and not (path in RCLPY_MODULES and mod == "rclpy"):
                offenders.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    # the node modules may use rclpy, but ROS message classes only through msg_adapters
    assert not offenders, "ROS imports outside msg_adapters/ and tgn_ros.ros.*:\n" + "\n".join(offenders)


def test_msg_adapters_do_not_import_rclpy_node_api():
    """msg_adapters may use message classes and rclpy.serialization, never rclpy nodes."""
    for path in sorted((ROOT / "msg_adapters").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        assert "create_node" not in text and "rclpy.init(" not in text, path


def test_import_lint_detects_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import os\nfrom visualization_msgs.msg import Marker\n")
    assert ("visualization_msgs", 2) in list(_imported_roots(bad))


@pytest.mark.skipif(shutil.which("colcon", path=os.path.dirname(sys.executable)) is None,
                    reason="colcon not installed in this environment")
def test_colcon_build_installs_ros2_run_entry(tmp_path):
    ws = tmp_path / "ws"
    (ws / "src").mkdir(parents=True)
    # a copy of the package sources (not the venv or generated data)
    ignore = shutil.ignore_patterns(".venv", ".git", "work_data", "build", "install", "log",
                                    "__pycache__", "*.egg-info", ".pytest_cache")
    shutil.copytree(ROOT, ws / "src" / "tgn_ros", ignore=ignore)
    colcon = os.path.join(os.path.dirname(sys.executable), "colcon")
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    proc = subprocess.run([colcon, "build", "--packages-select", "tgn_ros"], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    install = ws / "install" / "tgn_ros"
    node = install / "lib" / "tgn_ros" / "tgn_node"
    assert node.is_file() and os.access(node, os.X_OK)
    assert (install / "lib" / "tgn_ros" / "tgn").is_file()
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / "tgn_ros").is_file()
    assert (install / "share" / "tgn_ros" / "package.xml").is_file()
    assert (install / "share" / "tgn_ros" / "params" / "tgn_node.yaml").is_file()


def _module_imports():
    """{module: modules of tgn_ros / msg_adapters it imports at module level}."""
    def name(p: Path) -> str:
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    files = {name(p): p for pkg in ("tgn_ros", "msg_adapters") for p in (ROOT / pkg).rglob("*.py")}
    graph = {}
    for mod, path in files.items():
        pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        deps = set()
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.ImportFrom):
                base = pkg.split(".")[:len(pkg.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            deps.update(n for n in names if n in files and n != mod)
        graph[mod] = deps
    return graph


def _cycle(graph):
    """One import cycle as a list of modules, or None."""
    state = {}
    path = []

    def visit(v):
        state[v] = 1
        path.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return path[path.index(w):] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        state[v] = 2
        path.pop()
        return None

    for v in sorted(graph):
        if v not in state:
            found = visit(v)
            if found:
                return found
    return None


def test_no_import_cycle():
    graph = _module_imports()
    assert "tgn_ros.model.tgn" not in graph["tgn_ros.model.baselines"]
    assert "tgn_ros.model.baselines" not in graph["tgn_ros.model.tgn"]
    cycle = _cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
