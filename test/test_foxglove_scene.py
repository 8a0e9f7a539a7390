"""tgn_ros.replay.foxglove_scene: Predictions -> Foxglove SceneUpdate in an MCAP file, decoded back with the
SDK's own protobuf schema (a small wire-format reader: field numbers come from the schema's
FileDescriptorSet, not from this test)."""
import math
import struct

import numpy as np
import pytest
from mcap.reader import make_reader

from node_helpers import small_predictions
from tgn_ros.replay.foxglove_scene import TOPIC, SceneWriter, scene_update


def _varint(buf, i):
    shift = value = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def _wire(buf):
    """Protobuf wire format -> [(field number, value)] (bytes for length-delimited fields)."""
    out, i = [], 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _varint(buf, i)
        elif wt == 1:
            v, i = struct.unpack_from("<d", buf, i)[0], i + 8
        elif wt == 2:
            n, i = _varint(buf, i)
            v, i = bytes(buf[i:i + n]), i + n
        elif wt == 5:
            v, i = struct.unpack_from("<f", buf, i)[0], i + 4
        else:
            raise ValueError(f"wire type {wt}")
        out.append((num, v))
    return out


def _schema_fields(descriptor_set):
    """message name -> {field name: (number, type name)} from a FileDescriptorSet."""
    messages = {}
    for num, fdesc in _wire(descriptor_set):
        if num != 1:
            continue
        for n2, msg in _wire(fdesc):
            if n2 != 4:  # FileDescriptorProto.message_type
                continue
            parts = _wire(msg)
            name = next(v for n, v in parts if n == 1).decode()
            fields = {}
            for n3, fd in parts:
                if n3 == 2:  # DescriptorProto.field
                    f = dict((n, v) for n, v in _wire(fd))
                    fields[f[1].decode()] = (f[3], f.get(6, b"").decode().split(".")[-1])
            messages[name] = fields
    return messages


class Decoded:
    """A decoded message: ``get(name)`` -> list of values (nested messages decoded)."""

    def __init__(self, schema, name, buf):
        self.schema, self.name = schema, name
        by_number = {num: (fname, tname) for fname, (num, tname) in schema[name].items()}
        self.values = {}
        for num, v in _wire(buf):
            fname, tname = by_number[num]
            if isinstance(v, bytes) and tname in schema:
                v = Decoded(schema, tname, v)
            elif isinstance(v, bytes) and fname in ("id", "text", "frame_id"):
                v = v.decode()
            self.values.setdefault(fname, []).append(v)

    def get(self, name, default=None):
        return self.values.get(name, [] if default is None else [default])

    def one(self, name, default=0.0):
        vals = self.get(name)
        return vals[0] if vals else default


def _read(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = list(summary.schemas.values())
        channels = list(summary.channels.values())
        msgs = [(m.log_time, m.data) for _, _, m in reader.iter_messages()]
    return schemas, channels, msgs


def test_scene_updates_hold_paths_boxes_arrows_and_lights(tmp_path):
    pred = small_predictions()
    boxes = {"a": (0.0, 0.0, 0.0, 4.5, 1.8)}  # "b" has no current pose: its path starts at step 1
    elements = {7: (10.0, 0.0), 8: (-10.0, 5.0)}
    path = tmp_path / "scene.mcap"
    with SceneWriter(str(path)) as w:
        w.write(scene_update(pred, elements, boxes), 100_250_000_000)
        pred.stamp += 0.5
        w.write(scene_update(pred, elements, boxes), 100_750_000_000)
    schemas, channels, msgs = _read(path)
    assert [s.name for s in schemas] == ["foxglove.SceneUpdate"] and schemas[0].encoding == "protobuf"
    assert [c.topic for c in channels] == [TOPIC] and channels[0].message_encoding == "protobuf"
    assert [t for t, _ in msgs] == [100_250_000_000, 100_750_000_000]
    schema = _schema_fields(schemas[0].data)
    up = Decoded(schema, "SceneUpdate", msgs[0][1])
    assert [d.one("type", 0) for d in up.get("deletions")] == [1]  # ALL: the previous cycle's entities go
    ents = {e.one("id", ""): e for e in up.get("entities")}
    assert set(ents) == {"actor/a", "actor/b", "edge/a->b", "edge/b->a", "light/7", "light/8"}
    assert {e.get("frame_id")[0] for e in ents.values()} == {"map"}
    ts = ents["actor/a"].get("timestamp")[0]
    assert (ts.one("seconds", 0), ts.one("nanos", 0)) == (100, 250_000_000)  # google.protobuf.Timestamp

    def points(e):
        (line,) = e.get("lines")
        return np.array([[p.one("x"), p.one("y")] for p in line.get("points")])

    np.testing.assert_allclose(points(ents["actor/a"]), np.vstack([[0.0, 0.0], pred.positions[0]]))
    np.testing.assert_allclose(points(ents["actor/b"]), pred.positions[1])
    (cube,) = ents["actor/a"].get("cubes")
    size = cube.get("size")[0]
    assert (size.one("x"), size.one("y"), size.one("z")) == pytest.approx((4.5, 1.8, 1.5))
    assert ents["actor/b"].get("cubes") == []
    # GOING a -> b green, YIELDING b -> a red; the IGNORING element edge has no arrow
    (going,) = ents["edge/a->b"].get("arrows")
    assert going.get("color")[0].one("g") == pytest.approx(0.9) and going.get("color")[0].one("r") == 0.0
    (yielding,) = ents["edge/b->a"].get("arrows")
    assert yielding.get("color")[0].one("r") == pytest.approx(1.0)
    assert going.one("shaft_length") + going.one("head_length") == pytest.approx(math.hypot(*pred.positions[1, 0]))
    texts = {k: [t.one("text", "") for t in e.get("texts")] for k, e in ents.items() if k.startswith("light/")}
    assert texts == {"light/7": ["GREEN?"], "light/8": ["GREEN"]}  # 7 hidden: the model's argmax


def test_non_finite_paths_are_left_out():
    pred = small_predictions()
    pred.positions[1, 2, 0] = float("nan")
    data = scene_update(pred, {}, {}).encode()
    from foxglove.messages import SceneUpdate

    schema = _schema_fields(SceneUpdate.get_schema().data)
    ents = {e.one("id", ""): e for e in Decoded(schema, "SceneUpdate", data).get("entities")}
    assert ents["actor/b"].get("lines") == [] and len(ents["actor/a"].get("lines")) == 1
