"""MapRasterizer: pixel conventions (hand-computed), rotation, channels, elements, limits.

Convention under test (RasterSpec default: res 0.2, ahead 30, behind 10, side 20 -> 200x200):
pixel (r, c) centre is at node-frame x = -20 + (c + 0.5) * 0.2, y = 30 - (r + 0.5) * 0.2, so a
node-frame x maps to continuous column (x + 20) / 0.2 - 0.5 and y to row (30 - y) / 0.2 - 0.5.
Lines are 0.4 m = 2 px wide: they cover the pixel centres within 0.2 m of the line.
"""
import math

import numpy as np
import pytest

from tgn_ros.config import RasterSpec
from tgn_ros.scene.map_format import ControlRegion, Lane, MapData, TrafficElement, TurnRegion
from tgn_ros.scene.rasterizer import MapRasterError, MapRasterizer, node_to_pixel
from tgn_ros.types import ElementKind, LightState

NORTH, EAST, SOUTH = math.pi / 2, 0.0, -math.pi / 2


def straight_lane(lane_id, p0, p1, half_width=1.6, **kw):
    """Lane along p0 -> p1 with boundaries half_width to each side."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    left = np.array([-d[1], d[0]]) * half_width
    c = np.stack([p0, p1])
    return Lane(lane_id, c, c + left, c - left, **kw)


def cols(img):
    return np.nonzero(img.any(axis=0))[0].tolist()


def rows(img):
    return np.nonzero(img.any(axis=1))[0].tolist()


def test_node_to_pixel_formula():
    spec = RasterSpec()
    # x = -3 (3 m left): (17 / 0.2) - 0.5 = 84.5 ; y = 10 ahead: (20 / 0.2) - 0.5 = 99.5
    np.testing.assert_allclose(node_to_pixel(spec, [[-3.0, 10.0]]), [[84.5, 99.5]])
    np.testing.assert_allclose(node_to_pixel(spec, [[-20.0, 30.0], [20.0, -10.0]]), [[-0.5, -0.5], [199.5, 199.5]])


def test_lane_3m_left_lands_on_expected_columns():
    # north-south lane with centreline at x = -3, boundaries at -4.6 / -1.4; node at origin heading north
    lane = straight_lane("a", (-3.0, -60.0), (-3.0, 60.0), left_is_marker=True)
    r = MapRasterizer(MapData("t", "map", [lane]), RasterSpec())
    out = r.crop(np.array([[0.0, 0.0, NORTH]]))
    assert out.shape == (1, 7, 200, 200) and out.dtype == np.uint8
    assert set(np.unique(out)) <= {0, 255}
    # centreline 84.5 -> pixel centres x = -3.1 (col 84) and -2.9 (col 85)
    assert cols(out[0, 3]) == [84, 85]
    assert cols(out[0, 6]) == [84, 85]          # vehicle motion path: same lane
    # boundaries: (-4.6 + 20) / 0.2 - 0.5 = 76.5 and (-1.4 + 20) / 0.2 - 0.5 = 92.5
    assert cols(out[0, 0]) == [76, 77, 92, 93]
    assert cols(out[0, 4]) == [76, 77]          # only the LEFT boundary is a marker
    assert not out[0, 5].any() and not out[0, 1].any() and not out[0, 2].any()
    assert rows(out[0, 3]) == list(range(200))  # the lane runs through the whole crop
    # heading south the same lane is 3 m to the RIGHT: (3 + 20) / 0.2 - 0.5 = 114.5
    south = r.crop(np.array([[0.0, 0.0, SOUTH]]))
    assert cols(south[0, 3]) == [114, 115]
    assert cols(south[0, 4]) == [122, 123]      # left boundary at x = +4.6 -> 122.5


def test_line_10m_ahead_lands_on_expected_rows():
    # east-west lane at y = 10 from x = -5 to 5; node at origin heading north
    lane = straight_lane("a", (-5.0, 10.0), (5.0, 10.0))
    r = MapRasterizer(MapData("t", "map", [lane]), RasterSpec())
    out = r.crop(np.array([[0.0, 0.0, NORTH]]))
    # row = (30 - 10) / 0.2 - 0.5 = 99.5 -> rows 99 (y = 10.1) and 100 (y = 9.9)
    assert rows(out[0, 3]) == [99, 100]
    # columns from x = -5 to 5 -> (15 / 0.2 - 0.5 = 74.5) .. (25 / 0.2 - 0.5 = 124.5), plus
    # the 0.2 m cap past each end
    c = cols(out[0, 3])
    assert c[0] in (74, 75) and c[-1] in (124, 125)
    # seen from (0, 20) heading north the same lane is 10 m behind
    back = r.crop(np.array([[0.0, 20.0, NORTH]]))
    # y = -10 -> row (30 + 10) / 0.2 - 0.5 = 199.5 -> only row 199 is inside the crop
    assert rows(back[0, 3]) == [199]


def test_north_and_east_nodes_see_the_same_vertical_line():
    # node A at (0, 0) heading north, lane 3 m to its left (x = -3, running north);
    # node B at (300, 0) heading east, lane 3 m to its left (y = +3, running east)
    la = straight_lane("a", (-3.0, -60.0), (-3.0, 60.0), left_is_marker=True)
    lb = straight_lane("b", (240.0, 3.0), (360.0, 3.0), left_is_marker=True)
    r = MapRasterizer(MapData("t", "map", [la, lb]), RasterSpec())
    out = r.crop(np.array([[0.0, 0.0, NORTH], [300.0, 0.0, EAST]]))
    assert cols(out[1, 3]) == [84, 85]
    np.testing.assert_array_equal(out[0], out[1])


def test_rotated_heading_matches_within_a_pixel():
    # heading 30 deg, lane parallel to it 3 m to the left; nearest resampling: +-1 px
    h = math.radians(30.0)
    fwd, left = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
    origin = np.array([10.0, 20.0])
    lane = straight_lane("a", origin + 3 * left - 60 * fwd, origin + 3 * left + 60 * fwd)
    r = MapRasterizer(MapData("t", "map", [lane]), RasterSpec())
    out = r.crop(np.array([[origin[0], origin[1], h]]))[0, 3]
    for row in (0, 50, 150, 199):
        c = np.nonzero(out[row])[0]
        assert len(c) >= 1 and abs(c.mean() - 84.5) <= 1.0, (row, c)
    assert not out[:, :80].any() and not out[:, 90:].any()


def test_turn_regions_filled_and_union_not_xor():
    # two overlapping left-turn squares and one right-turn square
    sq = lambda x0, y0, s: np.array([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]], float)
    regions = [TurnRegion("left", sq(-5, 5, 10)), TurnRegion("left", sq(0, 10, 10)), TurnRegion("right", sq(-15, -5, 4))]
    r = MapRasterizer(MapData("t", "map", [], regions), RasterSpec())
    out = r.crop(np.array([[0.0, 0.0, NORTH]]))[0]
    px = lambda x, y: tuple(int(v) for v in np.round(node_to_pixel(r.spec, [x, y])[::-1]))  # (row, col)
    assert out[1][px(2.1, 12.1)] == 255     # inside both left squares: union, not XOR
    assert out[1][px(-4.1, 6.1)] == 255     # only in the first
    assert out[1][px(8.1, 18.1)] == 255     # only in the second
    assert out[1][px(-4.1, 18.1)] == 0      # in neither
    assert out[2][px(-13.1, -3.1)] == 255 and out[2][px(2.1, 12.1)] == 0
    assert not out[0].any() and not out[3].any()


def test_footpath_is_a_motion_path_but_not_a_vehicle_path():
    walk = straight_lane("w", (-3.0, -60.0), (-3.0, 60.0), allows_vehicles=False)
    r = MapRasterizer(MapData("t", "map", [walk]), RasterSpec())
    out = r.crop(np.array([[0.0, 0.0, NORTH]]))[0]
    assert cols(out[3]) == [84, 85] and not out[6].any()


def test_outside_map_is_zero_and_empty_crop_shapes():
    lane = straight_lane("a", (-3.0, -60.0), (-3.0, 60.0))
    r = MapRasterizer(MapData("t", "map", [lane]), RasterSpec())
    assert not r.crop(np.array([[1e4, -1e4, 0.3]])).any()
    assert r.crop(np.zeros((0, 3))).shape == (0, 7, 200, 200)
    re = MapRasterizer(MapData("t", "map", [lane]), RasterSpec(resolution=1.0, elements_in_raster=True))
    assert re.crop(np.zeros((0, 3))).shape == (0, 13, 40, 40)
    with pytest.raises(ValueError, match="NaN or inf"):
        r.crop(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        r.crop(np.zeros((2, 2)))


def test_other_resolutions_keep_the_convention():
    lane = straight_lane("a", (-3.0, -60.0), (-3.0, 60.0))
    m = MapData("t", "map", [lane])
    # 0.5 m/px: 80x80, 1 px lines; centreline column (17 / 0.5) - 0.5 = 33.5 -> cv2 rounds up: 34
    out = MapRasterizer(m, RasterSpec(resolution=0.5)).crop(np.array([[0.0, 0.0, NORTH]]))
    assert out.shape == (1, 7, 80, 80) and cols(out[0, 3]) == [34]
    # 1.0 m/px: 40x40; (17 / 1.0) - 0.5 = 16.5 -> 17
    out = MapRasterizer(m, RasterSpec(resolution=1.0)).crop(np.array([[0.0, 0.0, NORTH]]))
    assert out.shape == (1, 7, 40, 40) and cols(out[0, 3]) == [17]


def _element_map():
    light = TrafficElement(5, ElementKind.TRAFFIC_LIGHT, np.array([0.0, 10.0]),
                           [ControlRegion(np.array([0.0, 10.0]), np.array([0.0, 25.0]))])
    stop = TrafficElement(6, ElementKind.STOP_SIGN, np.array([-10.0, 10.0]),
                          [ControlRegion(np.array([-10.0, 10.0]), np.array([-10.0, 20.0]))])
    return MapData("t", "map", [straight_lane("a", (-3.0, -60.0), (-3.0, 60.0))], [], [light, stop])


@pytest.mark.parametrize("state,channel", [(LightState.RED, 9), (LightState.GREEN, 10),
                                           (LightState.YELLOW, 11), (None, 12)])
def test_elements_in_raster_follow_light_state(state, channel):
    r = MapRasterizer(_element_map(), RasterSpec(elements_in_raster=True))
    states = {} if state is None else {5: state}
    out = r.crop(np.array([[0.0, 0.0, NORTH]]), states)[0]
    assert out.shape == (13, 200, 200)
    assert cols(out[3]) == [84, 85]                      # map channels unchanged
    # light disc (radius 1 m) at node (0, 10): pixel rows 99/100, cols 99/100 set
    assert out[channel, 99:101, 99:101].all()
    # its control region runs from y = 10 to y = 25 on x = 0: row (30 - 20) / 0.2 - 0.5 = 49.5
    assert out[channel, 49, 99:101].all()
    for other in (9, 10, 11, 12):
        if other != channel:
            assert not out[other].any()
    # stop sign disc at node (-10, 10): col (10 / 0.2) - 0.5 = 49.5, row 99.5
    assert out[7, 99:101, 49:51].all() and not out[8].any()
    # the disc is about 1 m = 5 px in radius: nothing 2 m away
    assert not out[channel, 99, 85] and not out[channel, 99, 112]


def test_elements_out_of_view_are_not_drawn():
    r = MapRasterizer(_element_map(), RasterSpec(elements_in_raster=True))
    out = r.crop(np.array([[0.0, -60.0, SOUTH]]), {5: LightState.RED})[0]
    assert not out[7:].any()


def test_canvas_limit_refuses_huge_maps_clearly():
    big = MapData("huge", "map", [straight_lane("a", (0.0, 0.0), (20000.0, 20000.0))])
    with pytest.raises(MapRasterError, match=r"huge.*Mpx.*coarser"):
        MapRasterizer(big, RasterSpec(resolution=0.2))
    # the same map fits at 10 m/px
    r = MapRasterizer(big, RasterSpec(resolution=10.0, ahead=30, behind=10, side=20))
    assert r.canvas_bytes == r.canvas_shape[0] * r.canvas_shape[1] < 400e6


@pytest.mark.parametrize("res", [0.2, 0.5])   # 2-px quads and 1-px cv2 lines
def test_striped_drawing_equals_single_stripe(monkeypatch, res):
    # big maps are drawn in horizontal stripes; lines and regions crossing stripe borders must
    # come out exactly as when the canvas is drawn in one go
    import tgn_ros.scene.rasterizer as rz
    from tgn_ros.scene.builtin_scene import builtin_map

    m = builtin_map()
    spec = RasterSpec(resolution=res)
    whole = MapRasterizer(m, spec).canvas
    monkeypatch.setattr(rz, "_STRIPE_ROWS", 37)
    striped = MapRasterizer(m, spec).canvas
    assert whole.shape[0] > 37 * 5 and whole.any()
    np.testing.assert_array_equal(striped, whole)


def test_global_layer_matches_crop_of_axis_aligned_node():
    lane = straight_lane("a", (-3.0, -60.0), (-3.0, 60.0))
    r = MapRasterizer(MapData("t", "map", [lane]), RasterSpec())
    g = r.global_layer(3)
    col = r.map_to_canvas(np.array([-3.0, 0.0]))[0]         # continuous column of the centreline
    assert sorted(np.nonzero(g.any(axis=0))[0].tolist()) == [int(np.floor(col)), int(np.ceil(col))]
    with pytest.raises(ValueError):
        r.global_layer(7)
