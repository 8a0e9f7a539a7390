"""Named, seeded SUMO road networks with a mix of junction types (split BY NETWORK).

Each network is built in three SUMO steps, all deterministic from the spec:

1. ``netgenerate --grid | --spider | --rand`` with the spec's options and seed, writing plain XML
   (``.nod.xml`` / ``.edg.xml``);
2. the plain files are edited with a ``random.Random(seed)``: every *inner* junction (>= 3
   neighbouring junctions, not on the fringe) gets a type drawn from ``junction_mix`` (each type of
   the mix at least once when there are enough junctions; ``forced_junctions`` override), and every
   road (both directions together) gets a class -> lane count (1-4), speed limit and priority
   (higher classes are the major roads at priority junctions);
3. ``netconvert`` builds the final ``.net.xml`` (internal junction lanes on, no turnarounds,
   static signal programs with the spec's cycle time).

Junction types used: ``traffic_light`` (signalized), ``allway_stop``, ``priority_stop`` (minor
approaches stop), ``priority`` (minor approaches yield).

Left-hand traffic: ``lefthand(spec)`` is the same network built with ``netconvert --lefthand``,
named ``<name>_lh`` (``get_network`` knows every registry network's twin).

``build_network(spec, cache_dir)`` caches the result under ``cache_dir/<name>/`` keyed by the spec
(a changed spec rebuilds); it builds into a temporary folder and renames it, so a half-built
network is never reused.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, replace
from typing import Dict, List, Sequence, Tuple

from . import SumoError, run_sumo, sumo_binary

JUNCTION_TYPES = ("traffic_light", "allway_stop", "priority_stop", "priority")
SPLITS = ("train", "val", "test")

# road classes: (name, weight, lane choices, speed choices m/s, priority); ``highway`` (multi-lane,
# 90-110 km/h) and ``freeway`` (5-6 lanes, 80-105 km/h) are drawn only by networks whose
# ``road_classes`` give them a weight (a class appended with weight 0 leaves every other network's
# draws unchanged)
ROAD_CLASSES = (
    ("arterial", 0.25, (2, 3), (13.89, 16.67), 3),
    ("collector", 0.45, (1, 2), (11.11, 13.89), 2),
    ("local", 0.30, (1,), (8.33, 11.11), 1),
    ("highway", 0.0, (3, 4), (25.0, 30.56), 4),
    ("freeway", 0.0, (5, 6), (22.22, 25.0, 29.17), 5),
)


@dataclass(frozen=True)
class NetworkSpec:
    """One named network.

    ``options``: netgenerate options without the leading ``--`` as (key, value) pairs, e.g.
    ``(("grid.number", "3"), ("grid.length", "150"))``; ``generator`` adds ``--grid`` etc.
    ``junction_mix``: (junction type, weight) pairs drawn for inner junctions.
    ``road_classes``: weights of (arterial, collector, local[, highway]) roads.
    ``forced_junctions``: (junction id, type) pairs that override the draw.
    """

    name: str
    generator: str  # "grid" | "spider" | "rand"
    seed: int
    options: Tuple[Tuple[str, str], ...]
    split: str = "train"
    junction_mix: Tuple[Tuple[str, float], ...] = (
        ("traffic_light", 0.35), ("allway_stop", 0.2), ("priority_stop", 0.2), ("priority", 0.25))
    road_classes: Tuple[float, ...] = (0.25, 0.45, 0.30)
    tls_cycle: float = 60.0
    forced_junctions: Tuple[Tuple[str, str], ...] = ()
    netconvert_options: Tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.generator not in ("grid", "spider", "rand"):
            raise ValueError(f"network {self.name!r}: generator must be grid/spider/rand, got {self.generator!r}")
        if self.split not in SPLITS:
            raise ValueError(f"network {self.name!r}: split must be one of {SPLITS}, got {self.split!r}")
        for jt, _ in self.junction_mix + tuple((t, 1.0) for _, t in self.forced_junctions):
            if jt not in JUNCTION_TYPES:
                raise ValueError(f"network {self.name!r}: unknown junction type {jt!r}")

    def to_dict(self) -> Dict:
        return json.loads(json.dumps(asdict(self)))

    def digest(self) -> str:
        """Content hash of the spec (cache key)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def _o(**kw) -> Tuple[Tuple[str, str], ...]:
    """netgenerate options from keyword arguments: ``grid_number=3`` -> ("grid.number", "3")."""
    return tuple((k.replace("__", "-").replace("_", "."), str(v)) for k, v in kw.items())


TL_HEAVY = (("traffic_light", 0.6), ("allway_stop", 0.15), ("priority_stop", 0.1), ("priority", 0.15))
STOP_HEAVY = (("traffic_light", 0.2), ("allway_stop", 0.4), ("priority_stop", 0.25), ("priority", 0.15))
YIELD_HEAVY = (("traffic_light", 0.25), ("allway_stop", 0.1), ("priority_stop", 0.25), ("priority", 0.4))
BALANCED = (("traffic_light", 0.35), ("allway_stop", 0.2), ("priority_stop", 0.2), ("priority", 0.25))

_SPECS: List[NetworkSpec] = [
    # ---------------------------------------------------------------- train (12)
    NetworkSpec("grid3_a", "grid", 101, _o(grid_number=3, grid_length=150, grid_attach__length=80), "train", TL_HEAVY),
    NetworkSpec("grid3_b", "grid", 102, _o(grid_number=3, grid_length=120, grid_attach__length=70), "train", BALANCED,
                tls_cycle=80.0),
    NetworkSpec("grid2x3_c", "grid", 103, _o(grid_x__number=2, grid_y__number=3, grid_x__length=180,
                                             grid_y__length=110, grid_attach__length=80), "train", STOP_HEAVY),
    NetworkSpec("grid3_perturbed_d", "grid", 104, _o(grid_number=3, grid_length=140, grid_attach__length=70,
                                                     perturb__x=20, perturb__y=20), "train", YIELD_HEAVY),
    NetworkSpec("grid4x2_e", "grid", 105, _o(grid_x__number=4, grid_y__number=2, grid_x__length=130,
                                             grid_y__length=160, grid_attach__length=70), "train", BALANCED,
                tls_cycle=90.0),
    NetworkSpec("grid3_long_f", "grid", 106, _o(grid_number=3, grid_length=200, grid_attach__length=90), "train",
                TL_HEAVY, road_classes=(0.5, 0.4, 0.1), tls_cycle=90.0),
    NetworkSpec("spider4_g", "spider", 107, _o(spider_arm__number=4, spider_circle__number=2,
                                               spider_space__radius=100, spider_attach__length=70), "train", BALANCED),
    NetworkSpec("spider3_h", "spider", 108, _o(spider_arm__number=3, spider_circle__number=2,
                                               spider_space__radius=120, spider_attach__length=80), "train", STOP_HEAVY),
    NetworkSpec("spider5_i", "spider", 109, _o(spider_arm__number=5, spider_circle__number=1,
                                               spider_space__radius=130, spider_attach__length=70), "train", TL_HEAVY),
    NetworkSpec("rand_j", "rand", 110, _o(rand_iterations=25, rand_min__distance=110, rand_max__distance=220,
                                          rand_min__angle=50), "train", BALANCED),
    NetworkSpec("rand_k", "rand", 111, _o(rand_iterations=30, rand_min__distance=100, rand_max__distance=200,
                                          rand_min__angle=55, rand_connectivity=0.9), "train", YIELD_HEAVY),
    NetworkSpec("randgrid_l", "rand", 112, _o(rand_iterations=25, rand_grid="true", rand_min__distance=130,
                                              rand_max__distance=260), "train", STOP_HEAVY),
    # ---------------------------------------------------------------- validation (2)
    NetworkSpec("val_grid3", "grid", 201, _o(grid_number=3, grid_length=140, grid_attach__length=80), "val", BALANCED,
                tls_cycle=70.0),
    NetworkSpec("val_spider4", "spider", 202, _o(spider_arm__number=4, spider_circle__number=2,
                                                 spider_space__radius=110, spider_attach__length=70), "val", TL_HEAVY),
    # ---------------------------------------------------------------- test (3)
    NetworkSpec("test_grid3", "grid", 301, _o(grid_number=3, grid_length=160, grid_attach__length=80,
                                              perturb__x=10, perturb__y=10), "test", BALANCED, tls_cycle=75.0),
    NetworkSpec("test_spider4", "spider", 302, _o(spider_arm__number=4, spider_circle__number=2,
                                                  spider_space__radius=120, spider_attach__length=80), "test",
                STOP_HEAVY),
    NetworkSpec("test_rand", "rand", 303, _o(rand_iterations=25, rand_min__distance=110, rand_max__distance=220,
                                             rand_min__angle=50), "test", TL_HEAVY),
]

# tiny preset for CI: two junctions (signalized + all-way stop), short approaches
CI_NETWORK = NetworkSpec("ci_tiny", "grid", 7, _o(grid_x__number=2, grid_y__number=1, grid_x__length=90,
                                                  grid_attach__length=60), "test",
                         (("traffic_light", 1.0),), road_classes=(0.0, 1.0, 0.0), tls_cycle=30.0,
                         forced_junctions=(("A0", "traffic_light"), ("B0", "allway_stop")))
# product demo: a signalized and a stop-controlled intersection two blocks apart
DEMO_NETWORK = NetworkSpec("demo_corridor", "grid", 11, _o(grid_x__number=2, grid_y__number=1, grid_x__length=120,
                                                           grid_attach__length=80), "test",
                           (("traffic_light", 1.0),), road_classes=(0.5, 0.5, 0.0), tls_cycle=40.0,
                           forced_junctions=(("A0", "traffic_light"), ("B0", "allway_stop")))

# extra training networks (``tgn simulate --preset varied``, not in the ``full`` preset): long, fast
# multi-lane roads with sparse junctions where minor roads yield -- freeway-like traffic at 20-30 m/s
# with no traffic element ahead for hundreds of metres
NO_LIGHTS = (("priority", 0.75), ("priority_stop", 0.25))
HIGHWAY_SPECS: List[NetworkSpec] = [
    NetworkSpec("hw_rand_m", "rand", 121, _o(rand_iterations=12, rand_min__distance=450, rand_max__distance=900,
                                             rand_min__angle=60), "train", NO_LIGHTS,
                road_classes=(0.15, 0.15, 0.0, 0.7)),
    NetworkSpec("hw_grid_n", "grid", 122, _o(grid_x__number=4, grid_y__number=2, grid_x__length=600,
                                             grid_y__length=400, grid_attach__length=150), "train", NO_LIGHTS,
                road_classes=(0.2, 0.1, 0.0, 0.7)),
    NetworkSpec("hw_spider_o", "spider", 123, _o(spider_arm__number=3, spider_circle__number=1,
                                                 spider_space__radius=700, spider_attach__length=200), "train",
                NO_LIGHTS, road_classes=(0.2, 0.1, 0.0, 0.7)),
]
# wide freeway-like networks (``tgn simulate --preset freeway``): 5-6 lane roads at 22-29 m/s, a
# priority junction every 500-800 m, so that a model sees the lane rasters of a wide road (a dozen
# parallel lines across its 40 m window) with dense traffic on them
FREEWAY_SPECS: List[NetworkSpec] = [
    NetworkSpec("fw_grid_p", "grid", 124, _o(grid_x__number=3, grid_y__number=2, grid_x__length=800,
                                             grid_y__length=500, grid_attach__length=250), "train", NO_LIGHTS,
                road_classes=(0.15, 0.05, 0.0, 0.0, 0.8)),
    NetworkSpec("fw_spider_q", "spider", 125, _o(spider_arm__number=3, spider_circle__number=1,
                                                 spider_space__radius=800, spider_attach__length=250), "train",
                NO_LIGHTS, road_classes=(0.15, 0.05, 0.0, 0.0, 0.8)),
]
NETWORKS: Dict[str, NetworkSpec] = {s.name: s for s in _SPECS + HIGHWAY_SPECS + FREEWAY_SPECS + [CI_NETWORK, DEMO_NETWORK]}


LEFTHAND_SUFFIX = "_lh"


def lefthand(spec: NetworkSpec) -> NetworkSpec:
    """The left-hand twin of a network: the same nodes, edges, junction and road draws, built with
    ``netconvert --lefthand`` (traffic keeps to the left; the map's ``driving_side`` is ``left``),
    named ``<name>_lh``."""
    return replace(spec, name=spec.name + LEFTHAND_SUFFIX,
                   netconvert_options=spec.netconvert_options + ("--lefthand", "true"))


def get_network(name: str) -> NetworkSpec:
    """The registry network ``name``, or the ``lefthand`` twin of one for ``<name>_lh``."""
    if name not in NETWORKS and name.endswith(LEFTHAND_SUFFIX) and name[:-len(LEFTHAND_SUFFIX)] in NETWORKS:
        return lefthand(NETWORKS[name[:-len(LEFTHAND_SUFFIX)]])
    if name not in NETWORKS:
        raise KeyError(f"unknown network {name!r}; known: {', '.join(sorted(NETWORKS))} "
                       f"(and their left-hand twins <name>{LEFTHAND_SUFFIX})")
    return NETWORKS[name]


def networks_for_split(split: str) -> List[NetworkSpec]:
    """Registry networks of one split (``train``/``val``/``test``), excluding the ci/demo presets."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return [s for s in _SPECS if s.split == split]


# ---------------------------------------------------------------------------- building
def _netgenerate_cmd(spec: NetworkSpec, plain_prefix: str) -> List[str]:
    cmd = [sumo_binary("netgenerate"), f"--{spec.generator}", "--seed", str(spec.seed),
           "--plain-output-prefix", plain_prefix, "--output-file", plain_prefix + ".gen.net.xml",
           "--no-turnarounds", "true", "--default.lanenumber", "1"]
    for k, v in spec.options:
        cmd += [f"--{k}", v]
    return cmd


def _neighbours(edges: Sequence[ET.Element]) -> Dict[str, set]:
    nb: Dict[str, set] = {}
    for e in edges:
        a, b = e.get("from"), e.get("to")
        nb.setdefault(a, set()).add(b)
        nb.setdefault(b, set()).add(a)
    return nb


def assign_types(spec: NetworkSpec, nodes: Sequence[ET.Element], edges: Sequence[ET.Element]) -> Dict[str, str]:
    """Edit plain nodes/edges in place (types, lanes, speeds, priorities); returns {junction: type}.

    Deterministic from ``spec.seed``: iteration is over sorted ids.
    """
    rng = random.Random(spec.seed * 7919 + 17)
    nb = _neighbours(edges)
    inner = sorted(n.get("id") for n in nodes
                   if n.get("fringe") is None and len(nb.get(n.get("id"), ())) >= 3)
    types: Dict[str, str] = {}
    mix = [(t, w) for t, w in spec.junction_mix if w > 0]
    order = list(inner)
    rng.shuffle(order)
    for i, jid in enumerate(order):  # every type of the mix once first, then by weight
        types[jid] = mix[i][0] if i < len(mix) else rng.choices([t for t, _ in mix], [w for _, w in mix])[0]
    forced = dict(spec.forced_junctions)
    for jid in forced:
        if jid not in {n.get("id") for n in nodes}:
            raise SumoError(f"network {spec.name!r}: forced junction {jid!r} does not exist")
    types.update(forced)
    for n in nodes:
        jid = n.get("id")
        if jid in types:
            n.set("type", types[jid])
        elif n.get("type") == "traffic_light":
            n.set("type", "priority")
    # road classes per undirected road
    roads = sorted({tuple(sorted((e.get("from"), e.get("to")))) for e in edges})
    weights = list(spec.road_classes) + [0.0] * (len(ROAD_CLASSES) - len(spec.road_classes))
    road_attr: Dict[Tuple[str, str], Tuple[int, float, int]] = {}
    for r in roads:
        cname, _, lanes, speeds, prio = rng.choices(ROAD_CLASSES, weights)[0]
        road_attr[r] = (rng.choice(lanes), rng.choice(speeds), prio)
    for e in edges:
        lanes, speed, prio = road_attr[tuple(sorted((e.get("from"), e.get("to"))))]
        e.set("numLanes", str(lanes))
        e.set("speed", f"{speed:.2f}")
        e.set("priority", str(prio))
        for child in list(e):  # per-lane definitions from netgenerate would conflict with numLanes
            e.remove(child)
    return types


NETCONVERT_OPTIONS = ("--no-turnarounds", "true", "--tls.default-type", "static", "--junctions.corner-detail", "5",
                      "--default.junctions.radius", "6", "--no-internal-links", "false",
                      "--offset.disable-normalization", "true")


def netconvert_cmd(nod: str, edg: str, out: str, tls_cycle: float = 60.0, seed: int = 0,
                   extra: Sequence[str] = ()) -> List[str]:
    """netconvert command building ``out`` from plain node/edge files with the project's options."""
    return [sumo_binary("netconvert"), "--node-files", nod, "--edge-files", edg, "--output-file", out,
            *NETCONVERT_OPTIONS, "--tls.cycle.time", f"{tls_cycle:g}", "--seed", str(int(seed)), *extra]


def netconvert_plain(nod: str, edg: str, out: str, tls_cycle: float = 60.0, seed: int = 0,
                     extra: Sequence[str] = ()) -> str:
    """Build a net from hand-written ``.nod.xml`` / ``.edg.xml`` (e.g. test fixtures); returns ``out``."""
    run_sumo(netconvert_cmd(nod, edg, out, tls_cycle, seed, extra), f"netconvert {os.path.basename(nod)}")
    return out


def _write_xml(root: ET.Element, path: str) -> None:
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def build_network(spec: NetworkSpec, cache_dir: str) -> str:
    """Build (or reuse) the network; returns the path of ``cache_dir/<name>/<name>.net.xml``.

    Also writes ``spec.json`` (the spec, its digest and the drawn junction types) and the edited
    plain files next to it.  Raises ``SumoError`` when a SUMO tool fails.
    """
    final_dir = os.path.join(cache_dir, spec.name)
    net_path = os.path.join(final_dir, spec.name + ".net.xml")
    meta_path = os.path.join(final_dir, "spec.json")
    if os.path.isfile(net_path) and os.path.isfile(meta_path):
        try:
            with open(meta_path, encoding="utf-8") as f:
                if json.load(f).get("digest") == spec.digest():
                    return net_path
        except (OSError, ValueError):
            pass
    os.makedirs(cache_dir, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{spec.name}.", dir=cache_dir)
    try:
        prefix = os.path.join(tmp, "gen")
        run_sumo(_netgenerate_cmd(spec, prefix), f"network {spec.name!r} netgenerate")
        nod_tree, edg_tree = ET.parse(prefix + ".nod.xml"), ET.parse(prefix + ".edg.xml")
        nodes = nod_tree.getroot().findall("node")
        edges = edg_tree.getroot().findall("edge")
        if not edges:
            raise SumoError(f"network {spec.name!r}: netgenerate produced no edges")
        types = assign_types(spec, nodes, edges)
        nod, edg = os.path.join(tmp, spec.name + ".nod.xml"), os.path.join(tmp, spec.name + ".edg.xml")
        _write_xml(nod_tree.getroot(), nod)
        _write_xml(edg_tree.getroot(), edg)
        run_sumo(netconvert_cmd(nod, edg, os.path.join(tmp, spec.name + ".net.xml"), spec.tls_cycle, spec.seed,
                                 spec.netconvert_options),
                 f"network {spec.name!r} netconvert")
        for p in os.listdir(tmp):
            if p.startswith("gen."):
                os.remove(os.path.join(tmp, p))
        with open(os.path.join(tmp, "spec.json"), "w", encoding="utf-8") as f:
            json.dump({"spec": spec.to_dict(), "digest": spec.digest(), "junction_types": types}, f, indent=1,
                      sort_keys=True)
        if os.path.isdir(final_dir):
            shutil.rmtree(final_dir)
        os.replace(tmp, final_dir)
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
    return net_path


def junction_types(net_path: str) -> Dict[str, str]:
    """{junction id: type} of the non-internal junctions of a built ``.net.xml``."""
    out: Dict[str, str] = {}
    for _, el in ET.iterparse(net_path):
        if el.tag == "junction" and el.get("type") != "internal":
            out[el.get("id")] = el.get("type")
    return out
