"""Package layout rules: ROS imports only where allowed; every third-party import declared in
package.xml and setup.py; colcon builds a package that ``ros2 run`` can start, whose node imports
no offline stage."""
import ast
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from conftest import allowed_skips
from node_helpers import domain_for_test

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
    {"adaptation"},
    {"ros"},
    {"jobs"},
    {"bench"},
    {"cli"},
]
# rooms that run inside the node process: none of them may reach an offline stage
NODE_ROOMS = {"tgn_ros", "types", "config", "geometry", "paths", "metrics", "scene", "tracking", "interactions",
              "pipeline", "predictions", "model", "predictor", "msg_adapters", "ros"}
OFFLINE_ROOMS = {"evaluation", "sumo", "whatif", "replay", "importers", "render", "training", "adaptation", "jobs", "bench",
                 "cli"}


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


def _setup_requirements():
    """(INSTALL_REQUIRES, EXTRAS_REQUIRE) as setup.py defines them (read, not run)."""
    found = {}
    for node in ast.parse((ROOT / "setup.py").read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            if node.targets[0].id in ("INSTALL_REQUIRES", "EXTRAS_REQUIRE"):
                found[node.targets[0].id] = ast.literal_eval(node.value)
    return found["INSTALL_REQUIRES"], found["EXTRAS_REQUIRE"]


def _requirement_name(req: str) -> str:
    return re.split(r"[<>=!~\[; ]", req, maxsplit=1)[0]


def _package_xml_depends(kind: str = "exec_depend"):
    return {e.text for e in ET.parse(ROOT / "package.xml").getroot().findall(kind)}


# Every third-party module tgn_ros and msg_adapters import -> (its package.xml key, None without a
# rosdep key; its setup.py requirement, None for the ROS packages, which come with ROS).
THIRD_PARTY = {
    "numpy": ("python3-numpy", "numpy"),
    "torch": ("python3-pytorch-pip", "torch"),
    "onnxruntime": ("python3-onnxruntime-pip", "onnxruntime"),
    "cv2": ("python3-opencv", "opencv-python-headless"),
    "mcap": (None, "mcap"),
    "yaml": ("python3-yaml", "PyYAML"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "PIL": ("python3-matplotlib", "matplotlib"),  # Pillow comes with matplotlib
    "sumo": (None, "eclipse-sumo"),
    "libsumo": (None, "libsumo"),
    "sumolib": (None, "sumolib"),
    "lanelet2": (None, "lanelet2"),
    "commonroad": (None, "commonroad-io"),
    "foxglove": (None, "foxglove-sdk"),
    "onnx": (None, "onnx"),
    "rosidl_parser": ("rosidl_parser", None),
    **{m: (m, None) for m in ROS_MODULES - {"sensor_msgs", "rosidl_runtime_py", "std_srvs", "rosidl_parser"}},
}
# imported in the node's process (tgn_ros.ros and the rooms it may import): never an optional extra
NODE_THIRD_PARTY = {"numpy", "torch", "onnxruntime", "cv2", "rclpy"}


def _third_party_imports(module_level_only: bool = False):
    """{top-level module: rooms importing it} over every module of tgn_ros and msg_adapters
    (``module_level_only``: imports in a module's body, not those inside its functions)."""
    out = {}
    for pkg in ("tgn_ros", "msg_adapters"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mod = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            body = ast.parse(path.read_text(encoding="utf-8")).body
            top = {a.name.split(".")[0] for n in body if isinstance(n, ast.Import) for a in n.names}
            top |= {n.module.split(".")[0] for n in body if isinstance(n, ast.ImportFrom) and n.module and not n.level}
            for name, _ in _imported_roots(path):
                if name in sys.stdlib_module_names or name in ("tgn_ros", "msg_adapters"):
                    continue
                if not module_level_only or name in top:
                    out.setdefault(name, set()).add(_room(mod))
    return out


def test_every_third_party_import_is_declared_in_package_xml_and_setup_py():
    """A new import fails here until package.xml (rosdep) and setup.py (pip) declare it; the
    node's own libraries are install_requires, not an extra."""
    install, extras = _setup_requirements()
    required = {_requirement_name(r) for r in install}
    optional = {_requirement_name(r) for group in extras.values() for r in group}
    exec_depends = _package_xml_depends()
    imports = _third_party_imports()
    assert set(imports) <= set(THIRD_PARTY), f"undeclared imports: {sorted(set(imports) - set(THIRD_PARTY))}"
    for mod, rooms in sorted(imports.items()):
        key, req = THIRD_PARTY[mod]
        assert key is None or key in exec_depends, f"{mod} (imported in {sorted(rooms)}): no <exec_depend>{key}"
        assert req is None or req in required | optional, f"{mod}: {req} not in setup.py"
    # a module-level import in a room the node runs (a function's own import, like the ONNX
    # exporter's, loads only when that function runs)
    for mod, rooms in sorted(_third_party_imports(module_level_only=True).items()):
        req = THIRD_PARTY[mod][1]
        if rooms & NODE_ROOMS and req is not None:
            assert req in required, f"{mod} is imported in {sorted(rooms & NODE_ROOMS)}: {req} must be install_requires"
    assert NODE_THIRD_PARTY <= set(imports)
    for mod in NODE_THIRD_PARTY:
        key, req = THIRD_PARTY[mod]
        assert key in exec_depends and (req is None or req in required), mod
    # what package.xml declares is used (no stale key)
    used = {THIRD_PARTY[m][0] for m in imports} | {"unique_identifier_msgs"}  # in autoware_perception_msgs
    assert exec_depends <= used, f"declared but not imported: {sorted(exec_depends - used)}"


def test_setup_py_requirements_start_at_the_pinned_versions():
    """Each setup.py requirement is pinned in requirements.txt and allowed from exactly that
    version (setup.py's comment: up to the next major release)."""
    pins = {}
    for line in (ROOT / "requirements.txt").read_text(encoding="utf-8").splitlines():
        if "==" in line and not line.startswith("#"):
            name, version = line.split("==")
            pins[_requirement_name(name).lower()] = version.strip()
    install, extras = _setup_requirements()
    for req in install + [r for group in extras.values() for r in group]:
        name = _requirement_name(req)
        assert name.lower() in pins, f"{name} is not pinned in requirements.txt"
        lower = re.search(r">=([^,;]+)", req)
        assert lower and lower.group(1) == pins[name.lower()], f"{req}: requirements.txt pins {pins[name.lower()]}"
        assert "<" in req or name == "commonroad-io", f"{req}: no upper bound"


# modules of the offline stages (bags, training, evaluation, plotting, importers, the command
# line): the node's start-up path must load none of them
NODE_MUST_NOT_IMPORT = sorted({f"tgn_ros.{room}" for room in OFFLINE_ROOMS} | {
    "msg_adapters.bag", "msg_adapters.bag_schemas", "msg_adapters.scenario", "msg_adapters.recording",
    "mcap", "rosbags", "matplotlib", "onnx", "sumolib", "libsumo", "lanelet2", "commonroad", "foxglove"})
_IMPORT_PROBE = """
import importlib.metadata, json, sys
import tgn_ros.ros
from tgn_ros.paths import DEFAULT_DEMO_BAG, DEFAULT_MAP, DEFAULT_MODEL, package_data_path
main = [e for e in importlib.metadata.distribution("tgn-ros").entry_points if e.name == "tgn_node"][0].load()
loaded = sorted(m for m in sys.argv[1:] if m in sys.modules)
import msg_adapters.bag  # the control: an offline module is seen
print(json.dumps({"file": tgn_ros.__file__, "main": main is tgn_ros.ros.main, "loaded": loaded,
                  "control": [m for m in ("msg_adapters.bag", "mcap") if m in sys.modules],
                  "data": [package_data_path(n) for n in (DEFAULT_MODEL, "model.onnx", DEFAULT_MAP, DEFAULT_DEMO_BAG)]}))
"""


def _probe_imports(env, cwd):
    """Import the node's entry module in a fresh interpreter: {file, main, loaded, control, data}."""
    proc = subprocess.run([sys.executable, "-c", _IMPORT_PROBE, *NODE_MUST_NOT_IMPORT], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_importing_the_node_loads_no_offline_stage(tmp_path):
    """``tgn_node``'s module (``tgn_ros.ros``) imports no bag, training, evaluation or plotting code."""
    got = _probe_imports(dict(os.environ, PYTHONPATH=str(ROOT)), tmp_path)
    assert got["main"] and got["loaded"] == [], f"the node's start-up imports {got['loaded']}"
    assert got["control"] == ["msg_adapters.bag", "mcap"]  # the probe sees an offline import


def _start_installed_node(node_script: Path, env, cwd, timeout: float = 90.0):
    """Run the installed ``tgn_node`` until it logs its model and map; SIGINT; (log, exit code)."""
    proc = subprocess.Popen([str(node_script)], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    log = []
    deadline = time.monotonic() + timeout
    try:
        for line in proc.stdout:
            log.append(line)
            if "map " in line and "model " in line or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=30)
        log.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return "".join(log), proc.returncode


def test_colcon_build_installs_what_ros2_run_needs(tmp_path):
    """colcon (in requirements.txt, so never skipped) builds the package; the install tree holds
    the executables where ``ros2 run`` looks, the ament index entry, package.xml, every params
    file, the shipped model, ONNX file, demo map and bag, and the metadata of setup.py (entry
    points, requirements); from the install tree alone the node's module loads no offline stage,
    and the installed ``tgn_node`` starts on the installed model and map and ends on SIGINT."""
    ws = tmp_path / "ws"
    (ws / "src").mkdir(parents=True)
    # a copy of the package sources (not the venv or generated data)
    ignore = shutil.ignore_patterns(".venv", ".git", "work_data", "build", "install", "log",
                                    "__pycache__", "*.egg-info", ".pytest_cache", "runs", "results")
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
    assert (install / "share" / "tgn_ros" / "package.xml").read_bytes() == (ROOT / "package.xml").read_bytes()
    params = sorted(p.name for p in (install / "share" / "tgn_ros" / "params").glob("*.yaml"))
    assert params == sorted(p.name for p in (ROOT / "params").glob("*.yaml")) and "tgn_node.yaml" in params
    site = install / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    for name in ("model.pt", "model.onnx", "demo_map.json.gz", "demo.mcap"):
        shipped = site / "tgn_ros" / "data" / name
        assert shipped.is_file() and shipped.stat().st_size == (ROOT / "tgn_ros" / "data" / name).stat().st_size, name
    # setup.py's metadata as installed: entry points and requirements
    (egg,) = site.glob("tgn_ros-*.egg-info")
    entry = (egg / "entry_points.txt").read_text()
    assert "tgn_node = tgn_ros.ros:main" in entry and "tgn = tgn_ros.cli:main" in entry
    install_requires, extras = _setup_requirements()
    sections = {}
    section = ""
    for line in (egg / "requires.txt").read_text().splitlines():
        if line.startswith("["):
            section = line.strip("[]")
        elif line.strip():
            sections.setdefault(section, []).append(line.strip())
    def normal(reqs):  # setuptools writes the specifiers in its own order
        return sorted((_requirement_name(r), frozenset(r[len(_requirement_name(r)):].split(","))) for r in reqs)

    assert {k: normal(v) for k, v in sections.items()} == {k: normal(v) for k, v in {"": install_requires, **extras}.items()}
    # from the install tree (the environment `source install/setup.bash` gives), not the sources
    env["PYTHONPATH"] = str(site) + os.pathsep + env.get("PYTHONPATH", "")
    env["ROS_DOMAIN_ID"] = str(domain_for_test(61))
    got = _probe_imports(env, tmp_path)
    assert got["file"].startswith(str(site)) and got["main"], got
    assert got["loaded"] == [], f"the node's start-up imports {got['loaded']}"
    assert all(p.startswith(str(site)) and os.path.isfile(p) for p in got["data"]), got["data"]
    log, rc = _start_installed_node(node, env, tmp_path)
    data = re.escape(str(site / "tgn_ros" / "data"))
    assert re.search(rf"model {data}/model\.(pt|onnx) .*, map {data}/demo_map\.json\.gz ", log), log[-3000:]
    assert rc == 0, log[-3000:]


def test_every_allowed_skip_names_a_test_that_gives_its_reason():
    allowed = allowed_skips()
    assert 0 < len(allowed) <= 5  # a short list
    for (file, reason), why in allowed.items():
        path = ROOT / "test" / file
        assert path.is_file(), f"allowed_skips.txt: {file} is not a test file"
        assert f'"{reason}"' in path.read_text(encoding="utf-8"), f"{file} gives no skip reason {reason!r}"
        assert len(why) > 20, f"allowed_skips.txt: {file}: say why it may skip"


def test_a_skip_not_in_the_allowed_list_fails_the_run(tmp_path):
    """The suite's conftest on a tiny suite: an allowed skip passes, any other skip or xfail fails."""
    shutil.copy(ROOT / "test" / "conftest.py", tmp_path)
    shutil.copy(ROOT / "test" / "allowed_skips.txt", tmp_path)
    file, reason = next(iter(allowed_skips()))
    (tmp_path / file).write_text(f"import pytest\n\n\ndef test_allowed():\n    pytest.skip({reason!r})\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = lambda *args: subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args],
                                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    ok = run(file)
    assert ok.returncode == 0 and "skipped tests: 1, 0 not in allowed_skips.txt" in ok.stdout, ok.stdout
    (tmp_path / "test_other.py").write_text("import pytest\n\n\ndef test_gone():\n    pytest.skip('no model')\n\n\n"
                                            "@pytest.mark.xfail(reason='broken')\ndef test_broken():\n    assert False\n")
    bad = run(".")
    assert bad.returncode == 1, bad.stdout
    assert "NOT ALLOWED: test_other.py::test_gone: no model" in bad.stdout
    assert "NOT ALLOWED: test_other.py::test_broken: xfail: broken" in bad.stdout


def test_a_clean_environment_gets_the_declared_requirements(tmp_path):
    """The package built as a wheel and installed without its dependencies into a fresh venv
    (no site packages, no pip, none of requirements.txt): the executables and the package data
    are there, ``pip check`` names every install_requires entry as missing (what a resolver would
    install), and importing the node stops at a declared requirement, not at a first-party module.
    (The colcon build above runs in the project's venv: a clean one could not install colcon
    without a network.)"""
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "work_data", "build", "install", "log",
                                                             "__pycache__", "*.egg-info", ".pytest_cache", "runs",
                                                             "results"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    proc = subprocess.run(pip + ["wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "dist"), str(src)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (wheel,) = (tmp_path / "dist").glob("tgn_ros-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    proc = subprocess.run(pip + ["--python", str(py), "install", "-q", "--no-deps", "--no-index", str(wheel)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (venv / "bin" / "tgn_node").is_file() and (venv / "bin" / "tgn").is_file()
    env = {"PATH": os.environ.get("PATH", ""), "HOME": str(tmp_path)}
    probe = ("import importlib.util, json, sys; from tgn_ros.paths import package_data_path as p\n"
             "print(json.dumps([p(n) for n in ('model.pt', 'model.onnx', 'demo_map.json.gz', 'demo.mcap')]))\n"
             "import tgn_ros.ros")
    proc = subprocess.run([str(py), "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    data = json.loads(proc.stdout.strip())
    assert all(d.startswith(str(venv)) and os.path.isfile(d) for d in data), data
    missing = re.search(r"ModuleNotFoundError: No module named '([\w.]+)'", proc.stderr)
    assert proc.returncode != 0 and missing, proc.stderr[-2000:]
    install_requires, _ = _setup_requirements()
    key, req = THIRD_PARTY[missing.group(1).split(".")[0]]
    assert req in {_requirement_name(r) for r in install_requires} or key in _package_xml_depends(), missing.group(1)
    check = subprocess.run(pip + ["--python", str(py), "check"], cwd=tmp_path, capture_output=True, text=True,
                           timeout=120)
    named = set(re.findall(r"tgn-ros 0\.1\.0 requires ([\w.-]+), which is not installed", check.stdout))
    assert check.returncode == 1 and named == {_requirement_name(r).lower() for r in install_requires}, check.stdout
