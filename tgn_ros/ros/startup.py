"""What ``TgnNode`` loads at start-up: the map file and the model, then the ``Predictor`` on them.

A missing or invalid file (or a directory given as one) raises ``StartupError`` naming the file;
``tgn_ros.ros.entry.main`` turns it into a fatal log line and exit code 1.  A Lanelet2 ``.osm``
map is converted once and cached (``tgn_ros.scene.map_cache``); its coordinates come from the
``map_origin_lat`` / ``map_origin_lon`` parameters (with ``map_projection``) when they are set,
else from the map's ``local_x`` / ``local_y`` tags.
"""
from __future__ import annotations

import os
import time
from typing import Dict, Mapping, Tuple

from ..model.backend import load_for_backend
from ..model.device import resolve_device
from ..model.export import LoadedModel, ModelLoadError
from ..predictor import Predictor
from ..scene.lanelet2_map import Lanelet2CoordinatesError, Lanelet2ImportError
from ..scene.map_cache import Lanelet2Settings, MapLoad, load_lanelet2_cached
from ..scene.map_format import MapData, MapFormatError, load_map
from .node_params import fallback_spec, startup_overrides


class StartupError(RuntimeError):
    """The node cannot start (bad model / map file or parameter); the message names the cause."""


# km: a Lanelet2 map projected around map_origin_* must lie this close to the origin (a farther
# one has the origin of another place: one of the two parameters left unset, say)
MAX_ORIGIN_DISTANCE_KM = 100.0


def lanelet2_settings(prm: Mapping[str, object]) -> Lanelet2Settings:
    """The coordinate settings of a Lanelet2 ``map_path``: ``map_origin_lat`` / ``map_origin_lon``
    (both 0.0 = not set: the map's local_x / local_y tags) and ``map_projection``."""
    lat, lon = float(prm["map_origin_lat"]), float(prm["map_origin_lon"])
    origin = None if lat == 0.0 and lon == 0.0 else (lat, lon)
    return Lanelet2Settings(origin, str(prm["map_projection"]))


def _load_lanelet2(path: str, prm: Mapping[str, object]) -> MapLoad:
    """A Lanelet2 ``map_path``, converted or from the cache; its problems as ``StartupError``
    lines that name the file and the parameter to set."""
    settings = lanelet2_settings(prm)
    try:
        loaded = load_lanelet2_cached(path, settings, str(prm["map_cache_dir"]))
    except Lanelet2CoordinatesError as exc:
        raise StartupError(f"map_path {path!r}: {exc}: set map_origin_lat and map_origin_lon (deg, the origin "
                           "its lat/lon are projected around; map_projection) or give a map with local_x / "
                           "local_y tags") from None
    except (Lanelet2ImportError, OSError) as exc:
        raise StartupError(f"cannot load map_path {path!r} as a Lanelet2 map: {exc}; set map_path to a Lanelet2 "
                           ".osm with vehicle lanelets or a tgn_map file") from None
    if settings.origin is not None:
        x0, y0, x1, y1 = loaded.map.bounds()
        far = max(abs(x0), abs(y0), abs(x1), abs(y1)) / 1000.0
        if far > MAX_ORIGIN_DISTANCE_KM:
            raise StartupError(f"map_path {path!r} lies up to {far:.0f} km from map_origin_lat / map_origin_lon "
                               f"{settings.origin[0]}, {settings.origin[1]} (more than {MAX_ORIGIN_DISTANCE_KM:.0f} "
                               "km): set both to a point of the map")
    return loaded


def load_map_file(path: str, fixed_frame: str, prm: Mapping[str, object]) -> MapLoad:
    """The map at ``path`` (a tgn_map file, or a Lanelet2 ``.osm`` converted with the node
    parameters ``prm``, module docstring) and how it was loaded; its frame (when it names one)
    must be ``fixed_frame`` (no tf2)."""
    if os.path.isdir(path):
        raise StartupError(f"map_path {path!r} is a directory, not a map file")
    if path.lower().endswith(".osm"):
        loaded = _load_lanelet2(path, prm)
    else:
        t0 = time.perf_counter()
        try:
            m = load_map(path)
        except MapFormatError as exc:
            raise StartupError(f"cannot load map_path {path!r}: {exc}") from None
        loaded = MapLoad(m, "", False, time.perf_counter() - t0, "")
    m = loaded.map
    if m.frame_id and m.frame_id.lstrip("/") != fixed_frame.lstrip("/"):
        raise StartupError(f"map file {path!r} is in frame {m.frame_id!r} but fixed_frame is "
                           f"{fixed_frame!r} (no tf2 here: they must be the same)")
    return loaded


def load_model_file(path: str, prm: Mapping[str, object]) -> Tuple[LoadedModel, str]:
    """The model at ``path`` and which backend runs it, and why (``Predictor.backend_note``), by
    the node parameters ``inference_backend`` (``tgn_ros.model.backend``: auto, torchscript or
    onnx), ``device`` (where the TorchScript model runs, ``tgn_ros.model.device``) and
    ``torch_threads``."""
    if os.path.isdir(path):
        raise StartupError(f"model_path {path!r} is a directory, not a model file")
    try:
        device = resolve_device(str(prm["device"]))
    except ValueError as exc:
        raise StartupError(f"parameter 'device': {exc}") from None
    try:
        model, backend, why = load_for_backend(path, str(prm["inference_backend"]), device,
                                               threads=int(prm["torch_threads"]))
    except ValueError as exc:
        raise StartupError(f"parameter 'device': {prm['device']!r}: {exc}") from None
    except ModelLoadError as exc:
        raise StartupError(f"cannot load model_path {path!r}: {exc}") from None
    return model, f"{backend}, {why}"


def make_predictor(model: LoadedModel, backend_note: str, map_data: MapData, prm: Mapping[str, object],
                   model_values: Mapping[str, object], fixed_frame: str) -> Predictor:
    """The ``Predictor`` of ``model`` (of ``load_model_file``) on ``map_data``, set up from the node
    parameters ``prm``: the model's own pipeline configuration, except the ``MODEL_PARAMS``
    parameters whose values differ from the model's (``model_values``: ``model_parameters``);
    ``driving_side`` (auto: the map's) decides whether the model sees the scene mirrored."""
    predictor = Predictor(model, map_data, fixed_frame=fixed_frame,
                          torch_threads=int(prm["torch_threads"]), node_bucket=int(prm["node_bucket"]),
                          edge_bucket=int(prm["edge_bucket"]),
                          map_encoder_precision=str(prm["map_encoder_precision"]),
                          fallback=fallback_spec(prm), driving_side=str(prm["driving_side"]),
                          cv_blend=bool(prm["cv_blend"]),
                          **startup_overrides(prm, model_values))
    predictor.ego_id = prm["ego_id"] or None
    predictor.backend_note = backend_note
    return predictor
