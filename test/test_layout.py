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
# the ROS wiring: the node package tgn_ros.ros.* (the node and its simulated-time harness for
# replay, benchmarks and tests) and the benchmarks' probe processes tgn_ros.bench.ros.*
NODE_PACKAGE = ROOT / "tgn_ros" / "ros"
PROBE_PACKAGE = ROOT / "tgn_ros" / "bench" / "ros"
RCLPY_MODULES = set(NODE_PACKAGE.rglob("*.py")) | set(PROBE_PACKAGE.rglob("*.py"))


def _imported_roots(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0], node.lineno


def test_only_msg_adapters_and_node_import_ros():
    """rclpy only in tgn_ros.ros.* and tgn_ros.bench.ros.*, ROS message packages only in msg_adapters/."""
    assert (NODE_PACKAGE / "__init__.py") in RCLPY_MODULES
    offenders = []
    for path in sorted((ROOT / "tgn_ros").rglob("*.py")):
        for mod, line in _imported_roots(path):
            if mod in ROS_MODULES and not (path in RCLPY_MODULES and mod == "rclpy"):
                offenders.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    # the node modules may use rclpy, but ROS message classes only through msg_adapters
    assert not offenders, "ROS imports outside msg_adapters/, tgn_ros.ros.* and tgn_ros.bench.ros.*:\n" + "\n".join(offenders)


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


# The stages, lowest first: a module may import its own room and the rooms of lower layers, never
# a higher one (docs/architecture.md draws them). A room is a subpackage of tgn_ros, one of the
# shared base modules at the package root, or msg_adapters.
LAYERS = [
    {"tgn_ros", "types", "config", "geometry", "paths", "metrics"},
    {"scene"},
    {"tracking", "interactions"},
    {"pipeline", "predictions"},
    {"model"},
    {"predictor"},
    {"msg_adapters"},
    {"evaluation", "sumo", "whatif", "replay"},
    {"importers", "render"},
    {"training"},
    {"ros"},
    {"jobs"},
    {"bench"},
    {"cli"},
]
# rooms that run inside the node process: none of them may reach an offline stage
NODE_ROOMS = {"tgn_ros", "types", "config", "geometry", "paths", "metrics", "scene", "tracking", "interactions",
              "pipeline", "predictions", "model", "predictor", "msg_adapters", "ros"}
OFFLINE_ROOMS = {"evaluation", "sumo", "whatif", "replay", "importers", "render", "training", "jobs", "bench", "cli"}


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[0] if parts[0] == "msg_adapters" or len(parts) == 1 else parts[1]


def _layer_of(room: str) -> int:
    return next(i for i, rooms in enumerate(LAYERS) if room in rooms)


def _layer_violations(graph):
    bad = []
    for mod, deps in sorted(graph.items()):
        src = _room(mod)
        for dep in sorted(deps):
            dst = _room(dep)
            if src == dst:
                continue
            if _layer_of(dst) > _layer_of(src):
                bad.append(f"{mod} ({src}) imports {dep} ({dst}), a higher stage")
            elif src in NODE_ROOMS and dst in OFFLINE_ROOMS:
                bad.append(f"{mod} (runs in the node) imports {dep} (offline)")
    return bad


def test_every_room_has_a_layer_and_a_docstring():
    rooms = {_room(m) for m in _module_imports()}
    assert rooms <= set().union(*LAYERS), sorted(rooms - set().union(*LAYERS))
    for pkg in (ROOT / "tgn_ros").iterdir():
        if (pkg / "__init__.py").is_file():
            doc = ast.get_docstring(ast.parse((pkg / "__init__.py").read_text(encoding="utf-8")))
            assert doc and len(doc) > 80, f"{pkg.name}/__init__.py needs a docstring saying what it holds"


def test_no_import_from_a_lower_stage_to_a_higher_one():
    graph = _module_imports()
    bad = _layer_violations(graph)
    assert not bad, "\n".join(bad)
    # the rule catches a violation
    assert _layer_violations({"tgn_ros.scene.rasterizer": {"tgn_ros.model.tgn"}})
    assert _layer_violations({"tgn_ros.ros.startup": {"tgn_ros.training.dataset"}})
    assert not _layer_violations({"tgn_ros.model.tgn": {"tgn_ros.scene.graph_batch"}})


def test_node_stages_import_no_job_benchmark_or_rclpy():
    """tracking/, scene/ and model/ import no job, no benchmark and no rclpy, even inside a function."""
    for room in ("tracking", "scene", "model"):
        for path in sorted((ROOT / "tgn_ros" / room).rglob("*.py")):
            rel = path.relative_to(ROOT)
            for mod, line in _imported_roots(path):
                assert mod != "rclpy", f"{rel}:{line} imports rclpy"
            pkg = ".".join(rel.with_suffix("").parts[:-1])
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom):
                    base = pkg.split(".")[:len(pkg.split(".")) - node.level + 1] if node.level else []
                    targets = [".".join(base + ([node.module] if node.module else []))]
                    targets += [f"{targets[0]}.{a.name}" for a in node.names]
                elif isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                else:
                    continue
                for t in targets:
                    assert not t.startswith(("tgn_ros.jobs", "tgn_ros.bench")), f"{rel}:{node.lineno} imports {t}"


def test_package_root_holds_only_the_shared_base_modules():
    root = {p.stem for p in (ROOT / "tgn_ros").glob("*.py")}
    assert root == {"__init__", "cli", "types", "geometry", "config", "paths", "pipeline", "predictor",
                    "predictions", "metrics"}, sorted(root)
