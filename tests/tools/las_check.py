#!/usr/bin/env python3
"""Independent LAS reader for cross-checking waymark's LAS codec.

Written from the ASPRS LAS 1.4 R15 specification (public header block,
table 3; point data record formats 0-10) with the standard library only.
Parses the header and every point record of an uncompressed LAS 1.0-1.4 file
and prints one JSON object:

  {"points": N, "bbox_min": [x, y, z], "bbox_max": [x, y, z],
   "point_format": F, "version": "1.M", "header_bbox_min": [...],
   "header_bbox_max": [...], "scale": [...], "offset": [...]}

bbox_min/bbox_max are computed from the point records (X * scale + offset),
not copied from the header. "extra_bytes" lists the fields an Extra Bytes
VLR (LASF_Spec record 4, spec section 2.5.1.x "Extra Bytes") describes, each
with its name, data type, description and, read from every record after
the format's standard fields, its min, max and up to 64 distinct values.
Exit status 1 with a message on stderr when the file is not readable LAS.

usage: las_check.py FILE.las
"""

import json
import struct
import sys

# Sizes of the Extra Bytes data types 1-10 (uchar, char, ushort, short,
# ulong, long, ulonglong, longlong, float, double) and struct codes.
EXTRA_TYPES = {1: "B", 2: "b", 3: "H", 4: "h", 5: "I", 6: "i", 7: "Q", 8: "q", 9: "f", 10: "d"}

# Minimum record size of each point data record format (spec section 2.6).
BASE_RECORD_SIZE = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}


def fail(message):
    print("las_check: " + message, file=sys.stderr)
    sys.exit(1)


def parse_header(data):
    if len(data) < 227:
        fail("file too short for a LAS public header block")
    if data[0:4] != b"LASF":
        fail("missing 'LASF' file signature")
    major, minor = data[24], data[25]
    header_size, point_offset, _vlr_count = struct.unpack_from("<HII", data, 94)
    format_byte, record_length, legacy_count = struct.unpack_from("<BHI", data, 104)
    scale = struct.unpack_from("<3d", data, 131)
    offset = struct.unpack_from("<3d", data, 155)
    max_x, min_x, max_y, min_y, max_z, min_z = struct.unpack_from("<6d", data, 179)
    count = legacy_count
    if (major, minor) >= (1, 4):
        if header_size < 375 or len(data) < 375:
            fail("LAS 1.4 header shorter than 375 bytes")
        (count64,) = struct.unpack_from("<Q", data, 247)
        # In 1.4 the 64-bit "Number of Point Records" is authoritative; the
        # legacy field is zero for formats 6-10.
        if count64:
            count = count64
    if format_byte & 0xC0:
        fail("compressed point data (LAZ) is not plain LAS")
    return {
        "header_size": header_size,
        "vlr_count": _vlr_count,
        "version": "%d.%d" % (major, minor),
        "point_format": format_byte,
        "record_length": record_length,
        "point_offset": point_offset,
        "count": count,
        "scale": scale,
        "offset": offset,
        "header_min": [min_x, min_y, min_z],
        "header_max": [max_x, max_y, max_z],
    }


def scan_points(data, header):
    fmt = header["point_format"]
    length = header["record_length"]
    if fmt not in BASE_RECORD_SIZE:
        fail("unknown point data record format %d" % fmt)
    if length < BASE_RECORD_SIZE[fmt]:
        fail("record length %d below the %d bytes of format %d" % (length, BASE_RECORD_SIZE[fmt], fmt))
    start = header["point_offset"]
    end = start + header["count"] * length
    if end > len(data):
        fail("point records run past the end of the file")
    # Every format starts with signed 32-bit X, Y, Z; the rest is skipped.
    record = struct.Struct("<3l%dx" % (length - 12))
    lo = [None, None, None]
    hi = [None, None, None]
    for xyz in record.iter_unpack(memoryview(data)[start:end]):
        for axis in range(3):
            value = xyz[axis]
            if lo[axis] is None or value < lo[axis]:
                lo[axis] = value
            if hi[axis] is None or value > hi[axis]:
                hi[axis] = value
    if header["count"] == 0:
        return [], []
    scale, offset = header["scale"], header["offset"]
    to_units = lambda q, axis: q * scale[axis] + offset[axis]
    return [to_units(lo[a], a) for a in range(3)], [to_units(hi[a], a) for a in range(3)]


def parse_extra_bytes(data, header):
    """Extra Bytes descriptors (192 bytes each) from the VLRs after the header."""
    fields = []
    at = header["header_size"]
    for _ in range(header["vlr_count"]):
        if at + 54 > header["point_offset"]:
            fail("VLRs run into the point data")
        user_id = data[at + 2:at + 18].split(b"\0")[0]
        record_id, length = struct.unpack_from("<HH", data, at + 18)
        body = at + 54
        if user_id == b"LASF_Spec" and record_id == 4:
            if length % 192:
                fail("Extra Bytes VLR length %d is not a multiple of 192" % length)
            for d in range(body, body + length, 192):
                data_type = data[d + 2]
                if data_type == 0:  # undocumented bytes: 'options' holds the count
                    code = "%ds" % data[d + 3]
                elif data_type in EXTRA_TYPES:
                    code = EXTRA_TYPES[data_type]
                else:
                    fail("Extra Bytes data type %d is not in LAS 1.4 (0-10)" % data_type)
                fields.append({
                    "name": data[d + 4:d + 36].split(b"\0")[0].decode("ascii", "replace"),
                    "data_type": data_type,
                    "description": data[d + 160:d + 192].split(b"\0")[0].decode("ascii", "replace"),
                    "code": code,
                })
        at = body + length
    return fields


def scan_extra_bytes(data, header, fields):
    if not fields:
        return []
    base = BASE_RECORD_SIZE[header["point_format"]]
    layout = "<%dx" % base + "".join(f["code"] for f in fields)
    size = struct.calcsize(layout)
    if size > header["record_length"]:
        fail("extra bytes (%d) do not fit records of %d bytes" % (size - base, header["record_length"]))
    record = struct.Struct(layout + "%dx" % (header["record_length"] - size))
    start = header["point_offset"]
    values = [[] for _ in fields]
    for rec in record.iter_unpack(memoryview(data)[start:start + header["count"] * header["record_length"]]):
        for k, v in enumerate(rec):
            values[k].append(v)
    out = []
    for f, v in zip(fields, values):
        entry = {"name": f["name"], "data_type": f["data_type"], "description": f["description"]}
        if v and not f["code"].endswith("s"):
            entry["min"], entry["max"] = min(v), max(v)
            entry["distinct"] = sorted(set(v))[:64]
        out.append(entry)
    return out


def main(argv):
    if len(argv) != 2:
        fail("usage: las_check.py FILE.las")
    with open(argv[1], "rb") as f:
        data = f.read()
    header = parse_header(data)
    bbox_min, bbox_max = scan_points(data, header)
    extra = scan_extra_bytes(data, header, parse_extra_bytes(data, header))
    print(json.dumps({
        "points": header["count"],
        "bbox_min": bbox_min,
        "bbox_max": bbox_max,
        "point_format": header["point_format"],
        "version": header["version"],
        "header_bbox_min": header["header_min"],
        "header_bbox_max": header["header_max"],
        "scale": list(header["scale"]),
        "offset": list(header["offset"]),
        "extra_bytes": extra,
    }))


if __name__ == "__main__":
    main(sys.argv)
