#!/usr/bin/env python3
"""Independent reader for waymark's OGC 3D Tiles export.

Written from the 3D Tiles 1.0 specification (tileset JSON; Point Cloud
.pnts layout: 28-byte header, feature table and batch table, 8-byte
alignment) and the 3DTILES_draco_point_compression extension, with the
standard library only. The Draco data of every tile is decoded by Debian's
`draco_decoder` (Google's reference decoder, not waymark's code) into PLY,
whose vertices are read here.

Walks the tileset from the root, checks the structure and every tile, and
prints one JSON object:

  {"tiles": T, "points": N, "bbox_min": [x, y, z], "bbox_max": [x, y, z],
   "depth": D, "max_children": C, "draco_versions": ["2.2", ...]}

bbox is in the tileset's local frame (RTC_CENTER + decoded positions; the
root transform, if any, is not applied). Exit status 1 with a message on
stderr when something breaks the specification, 2 when draco_decoder is
not installed.

usage: tiles_check.py TILESET_DIR
"""

import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile

EXTENSION = "3DTILES_draco_point_compression"
PLY_TYPES = {"char": "b", "uchar": "B", "int8": "b", "uint8": "B", "short": "h", "ushort": "H",
             "int16": "h", "uint16": "H", "int": "i", "uint": "I", "int32": "i", "uint32": "I",
             "float": "f", "float32": "f", "double": "d", "float64": "d"}


def fail(message):
    print("tiles_check: " + message, file=sys.stderr)
    sys.exit(1)


def read_ply_positions(path):
    """Vertices (x, y, z) of a binary little-endian PLY."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header\n")
    if end < 0:
        fail("draco_decoder wrote no PLY header")
    header = data[:end].decode("ascii").splitlines()
    if "format binary_little_endian 1.0" not in header:
        fail("draco_decoder wrote an unexpected PLY format")
    count, props, in_vertex = 0, [], False
    for line in header:
        words = line.split()
        if words[:1] == ["element"]:
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
        elif words[:1] == ["property"] and in_vertex:
            if words[1] == "list":
                fail("unexpected list property in a point cloud")
            props.append((words[2], PLY_TYPES[words[1]]))
    names = [p[0] for p in props]
    if names[:3] != ["x", "y", "z"]:
        fail("PLY vertices do not start with x y z")
    record = struct.Struct("<" + "".join(p[1] for p in props))
    body = data[end + len(b"end_header\n"):]
    if len(body) < count * record.size:
        fail("PLY vertex data is truncated")
    return [record.unpack_from(body, i * record.size)[:3] for i in range(count)], names


def check_pnts(path, decoder, scratch):
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 28 or data[:4] != b"pnts":
        fail(path + ": no 'pnts' magic")
    version, length, ft_json, ft_bin, bt_json, bt_bin = struct.unpack_from("<6I", data, 4)
    if version != 1:
        fail(path + ": pnts version %d, expected 1" % version)
    if length != len(data):
        fail(path + ": byteLength %d but the file has %d bytes" % (length, len(data)))
    if 28 + ft_json + ft_bin + bt_json + bt_bin != length:
        fail(path + ": section lengths do not add up to byteLength")
    # Each section starts and ends on an 8-byte boundary of the tile.
    for name, end in (("feature table JSON", 28 + ft_json),
                      ("feature table binary", 28 + ft_json + ft_bin),
                      ("batch table JSON", 28 + ft_json + ft_bin + bt_json),
                      ("tile", length)):
        if end % 8:
            fail("%s: %s does not end on an 8-byte boundary" % (path, name))
    feature = json.loads(data[28:28 + ft_json].decode("utf-8"))
    count = feature.get("POINTS_LENGTH")
    if not isinstance(count, int) or count <= 0:
        fail(path + ": POINTS_LENGTH missing or not positive")
    if "POSITION" not in feature and "POSITION_QUANTIZED" not in feature:
        fail(path + ": no POSITION semantic")
    draco = feature.get("extensions", {}).get(EXTENSION)
    if draco is None:
        fail(path + ": feature table lacks " + EXTENSION)
    ids = dict(draco["properties"])
    for semantic in ids:
        if semantic not in feature:
            fail(path + ": compressed %s is not a feature table semantic" % semantic)
    if bt_json:
        batch = json.loads(data[28 + ft_json + ft_bin:28 + ft_json + ft_bin + bt_json].decode("utf-8"))
        for name, unique_id in batch.get("extensions", {}).get(EXTENSION, {}).get("properties", {}).items():
            if name not in batch or "componentType" not in batch[name] or "type" not in batch[name]:
                fail(path + ": compressed batch property %s is not fully declared" % name)
            if unique_id in ids.values():
                fail(path + ": Draco id %d used twice" % unique_id)
            ids[name] = unique_id
    start = 28 + ft_json + draco["byteOffset"]
    end = start + draco["byteLength"]
    if draco["byteOffset"] < 0 or end > 28 + ft_json + ft_bin:
        fail(path + ": Draco data outside the feature table binary")
    blob = data[start:end]
    if blob[:5] != b"DRACO":
        fail(path + ": compressed data is not a Draco stream")
    drc = os.path.join(scratch, "tile.drc")
    ply = os.path.join(scratch, "tile.ply")
    with open(drc, "wb") as f:
        f.write(blob)
    run = subprocess.run([decoder, "-i", drc, "-o", ply], capture_output=True, text=True, timeout=120)
    if run.returncode != 0:
        fail(path + ": draco_decoder failed: " + (run.stderr or run.stdout).strip())
    positions, names = read_ply_positions(ply)
    if len(positions) != count:
        fail(path + ": Draco holds %d points, POINTS_LENGTH says %d" % (len(positions), count))
    if "RGB" in ids and names[3:6] != ["red", "green", "blue"]:
        fail(path + ": RGB declared but the Draco data has no colour")
    centre = feature.get("RTC_CENTER", [0.0, 0.0, 0.0])
    lo = [min(p[a] for p in positions) + centre[a] for a in range(3)]
    hi = [max(p[a] for p in positions) + centre[a] for a in range(3)]
    return count, lo, hi, "%d.%d" % (blob[5], blob[6])


def walk(node, root_dir, parent_error, depth, stats, decoder, scratch):
    error = node.get("geometricError")
    if not isinstance(error, (int, float)) or error < 0:
        fail("a tile without a valid geometricError")
    if error > parent_error:
        fail("a child's geometricError %.3f exceeds its parent's %.3f" % (error, parent_error))
    box = node.get("boundingVolume", {}).get("box")
    if not isinstance(box, list) or len(box) != 12:
        fail("a tile's boundingVolume is not a 12-number box")
    if node.get("refine", "ADD") not in ("ADD", "REPLACE"):
        fail("refine must be ADD or REPLACE")
    stats["depth"] = max(stats["depth"], depth)
    children = node.get("children", [])
    stats["max_children"] = max(stats["max_children"], len(children))
    if "content" in node:
        count, lo, hi, version = check_pnts(os.path.join(root_dir, node["content"]["uri"]), decoder, scratch)
        # The box holds the tile's points (half extents along the axes here).
        for a in range(3):
            half = box[3 + 4 * a]
            if lo[a] < box[a] - half - 1e-3 or hi[a] > box[a] + half + 1e-3:
                fail("points of %s fall outside its bounding box" % node["content"]["uri"])
        stats["tiles"] += 1
        stats["points"] += count
        stats["versions"].add(version)
        stats["lo"] = [min(x, y) for x, y in zip(stats["lo"], lo)] if stats["lo"] else lo
        stats["hi"] = [max(x, y) for x, y in zip(stats["hi"], hi)] if stats["hi"] else hi
    for child in children:
        walk(child, root_dir, error, depth + 1, stats, decoder, scratch)


def main(argv):
    if len(argv) != 2:
        fail("usage: tiles_check.py TILESET_DIR")
    decoder = shutil.which("draco_decoder")
    if decoder is None:
        print("tiles_check: draco_decoder not installed (Debian package 'draco')", file=sys.stderr)
        sys.exit(2)
    with open(os.path.join(argv[1], "tileset.json"), encoding="utf-8") as f:
        tileset = json.load(f)
    if tileset.get("asset", {}).get("version") not in ("1.0", "1.1"):
        fail("asset.version must be 1.0")
    for key in ("extensionsUsed", "extensionsRequired"):
        if EXTENSION not in tileset.get(key, []):
            fail("%s does not list %s" % (key, EXTENSION))
    stats = {"tiles": 0, "points": 0, "depth": 0, "max_children": 0, "versions": set(),
             "lo": None, "hi": None}
    with tempfile.TemporaryDirectory() as scratch:
        walk(tileset["root"], argv[1], tileset["geometricError"], 0, stats, decoder, scratch)
    print(json.dumps({"tiles": stats["tiles"], "points": stats["points"], "bbox_min": stats["lo"],
                      "bbox_max": stats["hi"], "depth": stats["depth"],
                      "max_children": stats["max_children"],
                      "draco_versions": sorted(stats["versions"])}))


if __name__ == "__main__":
    main(sys.argv)
