"""The ROS 2 command-line conventions ``tgn replay`` follows: ``--params-file FILE`` (the node's
params YAML, as ``--ros-args --params-file``) and ``--remap FROM:=TO`` (a recorded topic played
on another name, as ``ros2 bag play --remap``).

A params file maps node names to ``ros__parameters``::

    /**:                      # every node
      ros__parameters:
        objects_type: autoware
    tgn_node:                 # or /tgn_node, /**/tgn_node, or nested namespaces ns: tgn_node:
      ros__parameters:
        rate_hz: 2.0

``load_params_file`` gives the parameters of one node (nested mappings below
``ros__parameters`` become dotted names, as rcl reads them; an entry naming the node exactly
overrides the wildcard entries).  ``parse_remaps`` reads the ``FROM:=TO`` pairs and
``remap_topics`` applies them to a bag's topics.  Errors are ``ValueError`` with a one-line
message naming the file or the argument.
"""
from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Tuple

import yaml

PARAMS_KEY = "ros__parameters"


class ParamsFileError(ValueError):
    """A ``--params-file`` that is missing, unreadable or not a ROS 2 params YAML."""


class RemapError(ValueError):
    """A ``--remap`` that is not ``FROM:=TO``, or remaps that put two topics on one name."""


# ----------------------------------------------------------------------------- params file
def _name_matches(pattern: List[str], name: List[str]) -> bool:
    """rcl's node-name wildcards on name tokens: ``**`` matches any number of tokens, ``*`` one."""
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_name_matches(rest, name[k:]) for k in range(len(name) + 1))
    if not name:
        return False
    return (head == "*" or head == name[0]) and _name_matches(rest, name[1:])


def _flatten(values: dict, prefix: str, path: str) -> Dict[str, object]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; a value that is empty (``~``) is an error."""
    out: Dict[str, object] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + ".", path))
        elif value is None:
            raise ParamsFileError(f"--params-file {path}: parameter {name!r} has no value")
        else:
            out[name] = value
    return out


def _entries(doc: dict, namespace: Tuple[str, ...], path: str) -> List[Tuple[Tuple[str, ...], dict]]:
    """Every (node name tokens, ros__parameters mapping) of a params document, in file order."""
    found = []
    for key, value in doc.items():
        tokens = namespace + tuple(t for t in str(key).split("/") if t)
        if not isinstance(value, dict):
            raise ParamsFileError(f"--params-file {path} is not a ROS 2 params file ({key!r} is not a "
                                  f"mapping of a node name to {PARAMS_KEY})")
        if PARAMS_KEY in value:
            params = value[PARAMS_KEY]
            if not isinstance(params, dict):
                raise ParamsFileError(f"--params-file {path}: {key}: {PARAMS_KEY} is not a mapping")
            found.append((tokens, params))
            rest = {k: v for k, v in value.items() if k != PARAMS_KEY}
        else:
            rest = value
        found.extend(_entries(rest, tokens, path))
    return found


def load_params_file(path: str, node_name: str) -> Dict[str, object]:
    """The parameters ROS 2 params file ``path`` gives the node ``/<node_name>`` (name -> YAML
    value); raises ``ParamsFileError`` (one line, naming the file) when the file is missing or
    unreadable, is not YAML, has no ``ros__parameters`` or none for this node."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except FileNotFoundError:
        raise ParamsFileError(f"--params-file {path} does not exist") from None
    except IsADirectoryError:
        raise ParamsFileError(f"--params-file {path} is a directory, not a params file") from None
    except OSError as exc:
        raise ParamsFileError(f"--params-file {path} cannot be read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ParamsFileError(f"--params-file {path} is not YAML{where}") from None
    if not isinstance(doc, dict) or not doc:
        raise ParamsFileError(f"--params-file {path} is not a ROS 2 params file "
                              f"(a mapping of node names to {PARAMS_KEY})")
    entries = _entries(doc, (), path)
    if not entries:
        raise ParamsFileError(f"--params-file {path} is not a ROS 2 params file (no {PARAMS_KEY})")
    name = [node_name]
    matching = [(tokens, params) for tokens, params in entries if _name_matches(list(tokens), name)]
    if not matching:
        named = ", ".join("/" + "/".join(tokens) for tokens, _ in entries)
        raise ParamsFileError(f"--params-file {path} has no parameters for {node_name} (it names {named}; "
                              f"use /** or {node_name})")
    out: Dict[str, object] = {}
    # wildcard entries first, then the ones naming the node: the exact name wins
    for tokens, params in sorted(matching, key=lambda e: any("*" in t for t in e[0]), reverse=True):
        out.update(_flatten(params, "", path))
    return out


# ----------------------------------------------------------------------------- remaps
def resolve_topic(name: str, node_name: str) -> str:
    """A topic name as the node resolves it: ``~/x`` -> ``/<node_name>/x``, ``x`` -> ``/x``."""
    if name.startswith("~/"):
        return f"/{node_name}/{name[2:]}"
    return name if name.startswith("/") else "/" + name


def parse_remaps(items: Iterable[str], node_name: str) -> Dict[str, str]:
    """``["FROM:=TO", ...]`` -> {recorded topic: topic it is played on}, names resolved
    (``resolve_topic``); raises ``RemapError`` for an item without ``:=``, with an empty side or
    whitespace in a name, or a FROM given twice with different targets."""
    out: Dict[str, str] = {}
    for item in items:
        src, sep, dst = str(item).partition(":=")
        if not sep or not src or not dst or any(c.isspace() for c in src + dst) or ":=" in dst:
            raise RemapError(f"--remap expects FROM:=TO (a recorded topic and the topic it is played on), got {item!r}")
        src, dst = resolve_topic(src, node_name), resolve_topic(dst, node_name)
        if out.get(src, dst) != dst:
            raise RemapError(f"--remap {src} given twice: to {out[src]} and to {dst}")
        out[src] = dst
    return out


def remap_topics(bag_topics: Dict[str, str], remaps: Optional[Dict[str, str]]) -> Dict[str, Tuple[str, str]]:
    """{played topic: (recorded topic, type)} of a bag's ``bag_topics`` (recorded topic -> type)
    under ``remaps``; raises ``RemapError`` when two recorded topics would be played on one name."""
    remaps = remaps or {}
    out: Dict[str, Tuple[str, str]] = {}
    for src in sorted(bag_topics):
        dst = remaps.get(src, src)
        if dst in out:
            other = out[dst][0]
            raise RemapError(f"--remap: the bag's topics {other} and {src} would both be played on {dst}")
        out[dst] = (src, bag_topics[src])
    return out
