"""Map rasterizer: the map is drawn ONCE into a global canvas, each node's raster is a crop of it.

Image convention of a node raster (``RasterSpec``; H = (ahead + behind) / res, W = 2 side / res):

* row 0 is ``ahead`` metres in front of the node, the last row ``behind`` metres behind it;
* column 0 is ``side`` metres to the node's LEFT, the last column ``side`` metres to its right;
* pixel (r, c) has its centre at node-frame ``x = -side + (c + 0.5) * res`` (x to the right),
  ``y = ahead - (r + 0.5) * res`` (y along the heading) — see ``node_to_pixel``.

So a node looks "up" the image, like a driver reading a map turned in the direction of travel.
Everything outside the map (or outside the global canvas) is 0.

Channels (``RasterSpec.channels``), values 0 or 255, no anti-aliasing:

* 0..6 the map (``config.MAP_CHANNELS``, order of ``map_format``): 0 all lane boundaries (left and
  right of every lane), 1 left-turn regions (filled), 2 right-turn regions (filled), 3 all motion
  paths (every centreline), 4 left lane-marker boundaries (a lane's left boundary where
  ``left_is_marker``), 5 right lane-marker boundaries, 6 vehicle motion paths (centrelines of
  lanes with ``allows_vehicles``).  Lines are ``max(1, round(line_width_m / res))`` px thick:
  the pixels whose centre lies within half that of the line (``draw_lines``).  Filled regions
  cover the pixels whose centre is inside, and those up to half a pixel outside (cv2 fills
  boundaries inclusively).  Overlapping regions are united (each polygon is filled on its own).
* 7..12 only when ``RasterSpec.elements_in_raster`` (``config.ELEMENT_CHANNELS``): stop sign,
  yield sign, red / green / yellow / unknown light.  Each element is a filled disc of radius
  ``ELEMENT_DISC_RADIUS_M`` at its position plus its control-region segments (start -> end, line
  thickness as above), in the channel of its kind — for a light, of its CURRENT state (the
  ``light_states`` given to ``crop``; missing ids are UNKNOWN).  These change every cycle, so they
  are drawn directly into the crops (only elements that can reach a crop), not into the canvas.

Implementation: the 7 map layers are bit-packed into one (Hg, Wg) uint8 canvas (bit c = channel
c) at ``spec.resolution`` over the map bounds plus a margin of the crop's circumradius, with the
grid aligned to multiples of the resolution.  ``crop`` does one ``cv2.warpAffine``
(INTER_NEAREST, so bits survive) per node and unpacks the bits with one ``cv2.LUT`` per channel
over all nodes: one warp moves all 7 channels, and no per-channel warp or channel transpose is
needed.

Memory bound: the canvas costs Hg * Wg bytes (1 byte/px for all 7 channels); a map whose canvas
would exceed ``max_canvas_px`` (default ``DEFAULT_MAX_CANVAS_PX`` = 400 Mpx = 400 MB) is refused
with ``MapRasterError`` (use a coarser resolution or split the map); the check runs before any
allocation.  Drawing uses horizontal stripes of ``_STRIPE_ROWS`` rows (padded, so the result is
identical to one drawing), so the peak extra memory is one stripe, not a second canvas.
"""
from __future__ import annotations

import math
import time
from typing import Dict, List, Mapping, Optional, Tuple

import cv2
import numpy as np

from ..config import ELEMENT_CHANNELS, MAP_CHANNELS, RasterSpec
from ..geometry import map_to_node_points
from ..types import ElementKind, LightState
from .map_format import MapData

DEFAULT_MAX_CANVAS_PX = 400_000_000
ELEMENT_DISC_RADIUS_M = 1.0
_SHIFT = 4                      # cv2 drawing: fixed-point sub-pixel bits
_ONE = 1 << _SHIFT
_STRIPE_ROWS = 4096
_STRIPE_PAD = 16
_NUM_MAP = len(MAP_CHANNELS)
# element channel index (within the full raster) per kind / light state
_ELEMENT_CHANNEL = {
    ElementKind.STOP_SIGN: _NUM_MAP + 0,
    ElementKind.YIELD_SIGN: _NUM_MAP + 1,
}
_LIGHT_CHANNEL = {
    LightState.RED: _NUM_MAP + 2,
    LightState.GREEN: _NUM_MAP + 3,
    LightState.YELLOW: _NUM_MAP + 4,
    LightState.UNKNOWN: _NUM_MAP + 5,
}
assert len(ELEMENT_CHANNELS) == 6 and len(MAP_CHANNELS) == 7


class MapRasterError(ValueError):
    """The map cannot be rasterized with the given spec (e.g. the canvas would be too large)."""


def line_thickness_px(spec: RasterSpec) -> int:
    """Line thickness in pixels used for every drawn line."""
    return max(1, int(round(spec.line_width_m / spec.resolution)))


def node_to_pixel(spec: RasterSpec, xy: np.ndarray) -> np.ndarray:
    """Node-frame points (..., 2) (x right, y ahead) -> continuous (col, row) (..., 2).

    Integer values are pixel centres: ``col = (x + side) / res - 0.5``, ``row = (ahead - y) / res - 0.5``.
    """
    xy = np.asarray(xy, np.float64)
    col = (xy[..., 0] + spec.side) / spec.resolution - 0.5
    row = (spec.ahead - xy[..., 1]) / spec.resolution - 0.5
    return np.stack([col, row], axis=-1)


def draw_lines(img: np.ndarray, polylines: List[np.ndarray], thickness: int, row_offset: int = 0) -> None:
    """Draw open polylines (each (P, 2) continuous pixel (col, row)) with value 255 into ``img``.

    ``row_offset``: ``img`` is the part of a bigger image starting at that row (coordinates are
    rounded to fixed point before the integer shift, so stripes match one whole drawing).

    Coverage: about the pixels whose centre lies within ``thickness / 2`` px of the line.
    ``thickness == 1`` uses ``cv2.polylines`` (sub-pixel endpoints, one pixel per step).  Thicker
    lines are one convex quad per segment (``cv2.fillConvexPoly``, which fills boundary pixels
    inclusively, so the quad's half-width is ``thickness / 2 - 0.5`` and it is extended by as much
    past both ends to close the joins).  ``cv2.polylines`` itself is not used for thick lines: it
    rounds the centre to a whole pixel and draws ``thickness + 1`` px.
    """
    polylines = [np.asarray(p, np.float64) for p in polylines if len(p) >= 2]
    if not polylines:
        return
    shift = np.array([0, row_offset * _ONE], np.int32)
    if thickness <= 1:
        cv2.polylines(img, [_fixed(p) - shift for p in polylines], False, 255, 1, cv2.LINE_8, _SHIFT)
        return
    p0 = np.concatenate([p[:-1] for p in polylines])
    p1 = np.concatenate([p[1:] for p in polylines])
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 1e-9
    if not np.any(keep):  # zero-length segments have no geometry to draw
        return
    p0, p1, d = p0[keep], p1[keep], d[keep] / length[keep, None]
    hw = thickness / 2.0 - 0.5
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) * hw
    a, b = p0 - d * hw, p1 + d * hw
    quads = np.stack([a + nrm, b + nrm, b - nrm, a - nrm], axis=1)  # (Q, 4, 2)
    h, w = img.shape[:2]
    lo, hi = quads.min(axis=1), quads.max(axis=1)
    inside = (hi[:, 0] >= -1) & (lo[:, 0] <= w) & (hi[:, 1] >= row_offset - 1) & (lo[:, 1] <= row_offset + h)
    fixed = np.round(quads[inside] * _ONE).astype(np.int32) - shift
    for q in fixed:
        cv2.fillConvexPoly(img, q, 255, cv2.LINE_8, _SHIFT)


def _fixed(pts: np.ndarray) -> np.ndarray:
    """Continuous pixel coords (P, 2) -> cv2 fixed-point int32 (P, 1, 2)."""
    return np.round(np.asarray(pts, np.float64) * _ONE).astype(np.int32).reshape(-1, 1, 2)


class MapRasterizer:
    """Global bit-packed map canvas + per-node crops.  See the module docstring for conventions.

    Attributes after construction: ``origin_x`` / ``top_y`` (map coords of the canvas' left and
    top edges), ``canvas_shape`` (Hg, Wg), ``canvas_bytes``, ``build_seconds`` (one-off drawing time).
    """

    def __init__(self, map_data: MapData, spec: RasterSpec,
                 max_canvas_px: int = DEFAULT_MAX_CANVAS_PX) -> None:
        t0 = time.perf_counter()
        self.map = map_data
        self.spec = spec
        self.res = float(spec.resolution)
        if not (self.res > 0 and math.isfinite(self.res)):
            raise MapRasterError(f"RasterSpec.resolution must be > 0, got {spec.resolution!r}")
        if spec.height <= 0 or spec.width <= 0:
            raise MapRasterError(f"RasterSpec gives an empty raster ({spec.height}x{spec.width})")
        self.thickness = line_thickness_px(spec)
        # margin: the farthest crop corner from the node, so every crop of a node on the map
        # lies on the canvas
        self.margin = math.hypot(max(spec.ahead, spec.behind), spec.side) + self.res
        xmin, ymin, xmax, ymax = map_data.bounds()
        if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
            raise MapRasterError(f"map {map_data.name!r} ({map_data.source_path or 'in memory'}): "
                                 f"geometry contains NaN or inf")
        res = self.res
        self.origin_x = math.floor((xmin - self.margin) / res) * res
        self.top_y = math.ceil((ymax + self.margin) / res) * res
        wg = int(math.ceil((xmax + self.margin - self.origin_x) / res - 1e-9))
        hg = int(math.ceil((self.top_y - (ymin - self.margin)) / res - 1e-9))
        if hg * wg > max_canvas_px:
            raise MapRasterError(
                f"map {map_data.name!r} ({map_data.source_path or 'in memory'}): the global raster "
                f"would be {wg}x{hg} px = {hg * wg / 1e6:.0f} Mpx at {res} m/px, over the limit of "
                f"{max_canvas_px / 1e6:.0f} Mpx; use a coarser RasterSpec.resolution or split the map")
        self.canvas_shape = (hg, wg)
        self.canvas = np.zeros((hg, wg), np.uint8)
        self._draw_map()
        self.canvas_bytes = int(self.canvas.nbytes)
        self._luts = [np.where((np.arange(256) >> c) & 1, 255, 0).astype(np.uint8) for c in range(_NUM_MAP)]
        self._prepare_elements()
        self.build_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ properties
    @property
    def channels(self) -> int:
        return self.spec.channels

    @property
    def raster_shape(self) -> Tuple[int, int, int]:
        """(C, H, W) of one node raster."""
        return (self.spec.channels, self.spec.height, self.spec.width)

    def map_to_canvas(self, xy: np.ndarray) -> np.ndarray:
        """Map points (..., 2) -> continuous canvas (col, row) (..., 2); integers are pixel centres."""
        xy = np.asarray(xy, np.float64)
        return np.stack([(xy[..., 0] - self.origin_x) / self.res - 0.5,
                         (self.top_y - xy[..., 1]) / self.res - 0.5], axis=-1)

    def global_layer(self, channel: int) -> np.ndarray:
        """(Hg, Wg) uint8 0/255 global layer of map channel ``channel`` (0..6)."""
        if not 0 <= channel < _NUM_MAP:
            raise ValueError(f"global_layer: map channel must be 0..{_NUM_MAP - 1}, got {channel}")
        return cv2.LUT(self.canvas, self._luts[channel])

    # ------------------------------------------------------------------ one-off drawing
    def _map_shapes(self) -> List[Tuple[int, List[np.ndarray], bool]]:
        """(bit, list of (P, 2) map polylines, filled) per map channel."""
        lanes = self.map.lanes
        left = [r.polygon for r in self.map.turn_regions if r.turn == "left"]
        right = [r.polygon for r in self.map.turn_regions if r.turn == "right"]
        return [
            (0, [l.left_boundary for l in lanes] + [l.right_boundary for l in lanes], False),
            (1, left, True),
            (2, right, True),
            (3, [l.centerline for l in lanes], False),
            (4, [l.left_boundary for l in lanes if l.left_is_marker], False),
            (5, [l.right_boundary for l in lanes if l.right_is_marker], False),
            (6, [l.centerline for l in lanes if l.allows_vehicles], False),
        ]

    def _draw_map(self) -> None:
        """Draw every layer, stripe by stripe: each stripe is drawn with ``_STRIPE_PAD`` extra rows
        above and below (cv2 clips 1-px lines at the image edge slightly differently from an
        unclipped line), and only its interior is kept, so stripes match one whole drawing."""
        hg, wg = self.canvas_shape
        shapes = [(bit, [self.map_to_canvas(p) for p in polys], filled)
                  for bit, polys, filled in self._map_shapes()]
        for r0 in range(0, hg, _STRIPE_ROWS):
            r1 = min(hg, r0 + _STRIPE_ROWS)
            top = r0 - _STRIPE_PAD if r0 > 0 else 0
            bottom = r1 + _STRIPE_PAD if r1 < hg else hg
            stripe = self.canvas[r0:r1]
            tmp = np.zeros((bottom - top, wg), np.uint8)
            inner = tmp[r0 - top: r0 - top + (r1 - r0)]
            shift = np.array([0, top * _ONE], np.int32)
            for bit, polys, filled in shapes:
                if not polys:
                    continue
                tmp[:] = 0
                if filled:
                    for poly in polys:  # one call each: cv2.fillPoly XORs overlapping polygons
                        cv2.fillPoly(tmp, [_fixed(poly) - shift], 255, cv2.LINE_8, _SHIFT)
                else:
                    draw_lines(tmp, polys, self.thickness, row_offset=top)
                np.bitwise_and(inner, np.uint8(1 << bit), out=inner)
                np.bitwise_or(stripe, inner, out=stripe)

    def _prepare_elements(self) -> None:
        """Element shapes in map metres, so a crop only applies its rigid transform to them.

        Control-region strokes are the same shapes ``draw_lines`` makes (quads for thick lines,
        2-point segments for 1-px lines), pre-built at this resolution.
        """
        els = self.map.elements
        self._el_ids = np.array([e.id for e in els], np.int64)
        self._el_kinds = [e.kind for e in els]
        self._el_pos = np.array([e.position for e in els], np.float64).reshape(-1, 2)
        # channel of stop / yield signs; -1 for lights (their channel follows the state per crop)
        self._el_static_chan = np.array([_ELEMENT_CHANNEL.get(k, -1) for k in self._el_kinds], np.int64)
        t, res = self.thickness, self.res
        shapes, owner = [], []
        for m, e in enumerate(els):
            for cr in e.control_regions:
                p0, p1 = np.asarray(cr.start, float), np.asarray(cr.end, float)
                d = p1 - p0
                length = float(np.hypot(d[0], d[1]))
                if length < 1e-9:
                    continue
                if t <= 1:
                    shapes.append(np.stack([p0, p1]))
                else:
                    d = d / length
                    hw = (t / 2.0 - 0.5) * res
                    nrm = np.array([-d[1], d[0]]) * hw
                    a, b = p0 - d * hw, p1 + d * hw
                    shapes.append(np.stack([a + nrm, b + nrm, b - nrm, a - nrm]))
                owner.append(m)
        npts = 2 if t <= 1 else 4
        self._el_shapes = np.array(shapes, np.float64).reshape(-1, npts, 2)   # (S, P, 2) map metres
        self._el_shape_owner = np.array(owner, np.int64)
        # reach of each element from its position (disc + strokes), for the visibility test
        reach = np.full(len(els), ELEMENT_DISC_RADIUS_M)
        if len(owner):
            dist = np.hypot(*(self._el_shapes - self._el_pos[self._el_shape_owner][:, None, :]).transpose(2, 0, 1))
            np.maximum.at(reach, self._el_shape_owner, dist.max(axis=1))
        self._el_reach = reach + 2 * res * t
        sp = self.spec
        self._crop_radius = math.hypot(max(sp.ahead, sp.behind), sp.side)

    # ------------------------------------------------------------------ per cycle
    def crop_affines(self, poses: np.ndarray) -> np.ndarray:
        """(N, 3) poses -> (N, 2, 3) affine maps from crop pixel (c, r) to canvas pixel (col, row).

        For heading h: ``col = sin h * c - cos h * r + tx``, ``row = cos h * c + sin h * r + ty``.
        """
        poses = np.asarray(poses, np.float64)
        s, c = np.sin(poses[:, 2]), np.cos(poses[:, 2])
        res, sp = self.res, self.spec
        a = res / 2 - sp.side          # node x of column 0's centre
        b = sp.ahead - res / 2          # node y of row 0's centre
        m = np.empty((len(poses), 2, 3))
        m[:, 0, 0], m[:, 0, 1] = s, -c
        m[:, 1, 0], m[:, 1, 1] = c, s
        m[:, 0, 2] = (poses[:, 0] - self.origin_x + a * s + b * c) / res - 0.5
        m[:, 1, 2] = (self.top_y - poses[:, 1] + a * c - b * s) / res - 0.5
        return m

    def crop(self, poses: np.ndarray, light_states: Optional[Mapping[int, LightState]] = None) -> np.ndarray:
        """poses (N, 3) map-frame (x, y, heading) -> rasters (N, C, H, W) uint8 0/255.

        ``light_states`` (map light id -> state; missing = UNKNOWN) is used only when
        ``spec.elements_in_raster``.  Raises ValueError for a malformed or non-finite pose.
        """
        poses = np.asarray(poses, np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"MapRasterizer.crop: poses must be (N, 3), got shape {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("MapRasterizer.crop: poses contain NaN or inf")
        n = poses.shape[0]
        c_all, h, w = self.raster_shape
        if n == 0:
            return np.zeros((0, c_all, h, w), np.uint8)
        affines = self.crop_affines(poses)
        warped = np.empty((n, h, w), np.uint8)
        flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        for i in range(n):
            cv2.warpAffine(self.canvas, affines[i], (w, h), dst=warped[i], flags=flags,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        out = np.empty((n, c_all, h, w), np.uint8)
        flat = warped.reshape(n * h, w)
        for ch in range(_NUM_MAP):  # one LUT per channel over all nodes (faster than per node)
            out[:, ch] = cv2.LUT(flat, self._luts[ch]).reshape(n, h, w)
        if c_all > _NUM_MAP:
            out[:, _NUM_MAP:] = 0
            if len(self._el_ids):
                self._draw_elements(out, poses, light_states or {})
        return out

    def _element_channels(self, light_states: Mapping[int, LightState], among: np.ndarray) -> np.ndarray:
        """(M,) raster channel per element; lights only looked up for the elements in ``among``."""
        chans = self._el_static_chan.copy()
        for m in np.unique(among).tolist():
            if chans[m] < 0:
                try:
                    state = LightState(light_states.get(int(self._el_ids[m]), LightState.UNKNOWN))
                except ValueError:
                    state = LightState.UNKNOWN
                chans[m] = _LIGHT_CHANNEL[state]
        return chans

    def _draw_elements(self, out: np.ndarray, poses: np.ndarray, light_states: Mapping[int, LightState]) -> None:
        """Draw discs and control-region strokes of the elements that can reach each crop."""
        d = np.hypot(poses[:, None, 0] - self._el_pos[None, :, 0], poses[:, None, 1] - self._el_pos[None, :, 1])
        visible = d <= self._crop_radius + self._el_reach[None, :]        # (N, M), conservative
        if not visible.any():
            return
        vi, vm = np.nonzero(visible)
        chans = self._element_channels(light_states, vm)
        centres = map_to_node_points(self._el_pos[vm][:, None, :], poses[vi, :2], poses[vi, 2])[:, 0]
        centres = np.round(node_to_pixel(self.spec, centres) * _ONE).astype(np.int64)
        radius = max(1, int(round(ELEMENT_DISC_RADIUS_M / self.res * _ONE)))
        for i, m, (cx, cy) in zip(vi.tolist(), vm.tolist(), centres.tolist()):
            cv2.circle(out[i, chans[m]], (cx, cy), radius, 255, -1, cv2.LINE_8, _SHIFT)
        if not len(self._el_shape_owner):
            return
        si, ss = np.nonzero(visible[:, self._el_shape_owner])                # (node, shape) pairs
        pts = map_to_node_points(self._el_shapes[ss], poses[si, :2], poses[si, 2])
        fixed = np.round(node_to_pixel(self.spec, pts) * _ONE).astype(np.int32)  # (K, P, 2)
        owner = self._el_shape_owner[ss]
        if self.thickness <= 1:
            for i, m, seg in zip(si.tolist(), owner.tolist(), fixed):
                cv2.polylines(out[i, chans[m]], [seg.reshape(-1, 1, 2)], False, 255, 1, cv2.LINE_8, _SHIFT)
        else:
            for i, m, quad in zip(si.tolist(), owner.tolist(), fixed):
                cv2.fillConvexPoly(out[i, chans[m]], quad, 255, cv2.LINE_8, _SHIFT)


def composite(raster: np.ndarray, colours: Optional[Dict[int, Tuple[int, int, int]]] = None) -> np.ndarray:
    """(C, H, W) uint8 raster -> (H, W, 3) BGR image; channels painted in ``colours`` order (later on top)."""
    colours = colours or CHANNEL_COLOURS
    c, h, w = raster.shape
    img = np.zeros((h, w, 3), np.uint8)
    for ch, colour in colours.items():
        if ch < c:
            img[raster[ch] > 0] = colour
    return img


# BGR colours for pictures (demo): filled regions first so lines stay visible
CHANNEL_COLOURS: Dict[int, Tuple[int, int, int]] = {
    1: (90, 40, 40), 2: (40, 90, 40), 0: (160, 160, 160), 3: (80, 80, 200), 6: (0, 200, 255),
    4: (255, 255, 255), 5: (255, 200, 0),
    7: (0, 0, 255), 8: (0, 140, 255), 9: (0, 0, 230), 10: (0, 230, 0), 11: (0, 230, 230), 12: (200, 0, 200),
}
