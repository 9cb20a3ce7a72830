"""A thin Python client of waymarkd (the gRPC API in proto/waymark/v1).

The message classes and the stub are generated from the same proto as the C++
client, at build time, into the build tree (CMake target
``waymark_python_stubs``: ``build/client/python/waymark/v1/``); nothing generated
is committed. This module only adds what every caller would otherwise write
again: the key's metadata, "open or create" for maps, a StreamScans call as an
object with ``send``/``next_ack``, and scans read from a KITTI-layout folder
into packed float32 payloads (never a message per point).

    from waymark_client import Client, read_scan_folder
    client = Client("127.0.0.1:50051", key)
    client.open_map("site")
    with client.open_session("site", "robot-7") as session:
        for scan in read_scan_folder("drive"):
            ack = session.add_scan(scan)        # waits for its acknowledgement
            print(ack.sequence, ack.durable, ack.pose[0][3])

Failures raise WaymarkError with the server's status code and message.
"""

from __future__ import annotations

import array
import json
import os
import queue
import re
import sys
from dataclasses import dataclass, field
from typing import Iterator, List, Optional, Sequence

import grpc


def _import_stubs():
    """The generated modules: on sys.path already, else from the build tree
    (WAYMARK_PYTHON_STUBS, or build/client/python beside this source tree)."""
    try:
        from waymark.v1 import waymark_pb2, waymark_pb2_grpc  # noqa: F401
    except ImportError:
        here = os.path.dirname(os.path.abspath(__file__))
        default = os.path.join(here, "..", "..", "..", "build", "client", "python")
        stubs = os.environ.get("WAYMARK_PYTHON_STUBS", default)
        if not os.path.isfile(os.path.join(stubs, "waymark", "v1", "waymark_pb2.py")):
            raise ImportError(
                "waymark_client: the generated stubs are missing; build the CMake target "
                "waymark_python_stubs and put build/client/python on PYTHONPATH (or set "
                "WAYMARK_PYTHON_STUBS to that folder)")
        sys.path.insert(0, os.path.normpath(stubs))
        from waymark.v1 import waymark_pb2, waymark_pb2_grpc  # noqa: F401
    return waymark_pb2, waymark_pb2_grpc


pb, pb_grpc = _import_stubs()

__all__ = ["Client", "StreamSession", "Ack", "WaymarkError", "read_scan_folder", "scan_message",
           "pb", "pb_grpc"]


class WaymarkError(RuntimeError):
    """A failed call: `code` is the grpc.StatusCode, the text is the server's message."""

    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message


def _raised(error: grpc.RpcError) -> WaymarkError:
    return WaymarkError(error.code(), error.details() or "")


@dataclass
class Ack:
    """What the server did with one scan (a ScanAck)."""
    sequence: int
    durable: bool  # committed to the store: a resumed client starts after it
    duplicate: bool
    keyframe: bool
    failed: bool  # odometry failed; the pose is a prediction
    error: str  # what went wrong with this scan ("" when nothing did)
    pose: List[List[float]]  # T_map_sensor, 4x4 row-major

    @staticmethod
    def of(message) -> "Ack":
        m = list(message.pose.m)
        pose = [m[4 * r:4 * r + 4] for r in range(4)] if len(m) == 16 else \
            [[1.0 if r == c else 0.0 for c in range(4)] for r in range(4)]
        return Ack(message.sequence, message.durable, message.duplicate, message.keyframe,
                   message.failed, message.error, pose)


# ---------------------------------------------------------------- scans from disk

def _natural_key(name: str):
    """Digit runs compare as numbers: 2.bin before 10.bin (as the C++ reader orders)."""
    return [(0, int(part), "") if part.isdigit() else (1, 0, part)
            for part in re.split(r"(\d+)", name) if part]


def scan_message(kitti_bytes: bytes, timestamp_s: float = 0.0,
                 point_times: Optional[bytes] = None, sequence: Optional[int] = None):
    """A Scan from the bytes of a KITTI .bin (float32 x y z reflectance a point):
    packed xyz and intensity, and per-point times (float32 seconds after
    timestamp_s, one a point) when given."""
    if len(kitti_bytes) == 0 or len(kitti_bytes) % 16 != 0:
        raise ValueError(f"a KITTI .bin holds 16 bytes a point, not {len(kitti_bytes)} bytes")
    values = array.array("f")
    values.frombytes(kitti_bytes)
    if sys.byteorder != "little":
        values.byteswap()
    n = len(values) // 4
    xyz = array.array("f", bytes(12 * n))
    xyz[0::3], xyz[1::3], xyz[2::3] = values[0::4], values[1::4], values[2::4]
    intensity = values[3::4]
    if sys.byteorder != "little":
        xyz.byteswap()
        intensity.byteswap()
    cloud = pb.PointCloud(point_count=n, xyz=xyz.tobytes(), intensity=intensity.tobytes())
    if point_times is not None:
        if len(point_times) != 4 * n:
            raise ValueError(f"{len(point_times) // 4} per-point times for {n} points")
        cloud.time_s = point_times
    scan = pb.Scan(timestamp_s=timestamp_s, cloud=cloud)
    if sequence is not None:
        scan.sequence = sequence
    return scan


def read_scan_folder(folder: str) -> Iterator:
    """Scans of a KITTI-layout folder, in file order, the way `waymark stream`
    reads it: FOLDER/velodyne/*.bin (or *.bin in FOLDER), sweep times from
    FOLDER/times.txt, per-point times from FOLDER/times/NAME.bin unless
    FOLDER/sim.json says the points are already deskewed."""
    clouds = os.path.join(folder, "velodyne")
    if not os.path.isdir(clouds):
        clouds = folder
    names = sorted((n for n in os.listdir(clouds) if n.endswith(".bin")), key=_natural_key)
    if not names:
        raise ValueError(f"{clouds}: no KITTI .bin scans")
    times: List[float] = []
    times_txt = os.path.join(folder, "times.txt")
    if os.path.isfile(times_txt):
        with open(times_txt) as f:
            times = [float(t) for t in f.read().split()]
    deskewed = False
    sim_json = os.path.join(folder, "sim.json")
    if os.path.isfile(sim_json):
        with open(sim_json) as f:
            deskewed = json.load(f).get("deskewed") is True
    point_times_dir = os.path.join(folder, "times")
    for i, name in enumerate(names):
        with open(os.path.join(clouds, name), "rb") as f:
            points = f.read()
        point_times = None
        times_file = os.path.join(point_times_dir, name)
        if not deskewed and os.path.isfile(times_file):
            with open(times_file, "rb") as f:
                point_times = f.read()
            if len(point_times) * 4 != len(points):
                point_times = None  # not one a point: the scan goes without them
        yield scan_message(points, times[i] if i < len(times) else 0.0, point_times)


# ---------------------------------------------------------------- the service

class StreamSession:
    """One StreamScans call: scans in, one Ack per scan out, in order.

    `send` queues a scan (gRPC's flow control holds the queue back when the
    server is busy); `next_ack` waits for the next acknowledgement and keeps
    keyframe events in `keyframes`. `add_scan` is both, in lockstep."""

    def __init__(self, stub, metadata, start, max_queued: int = 4):
        self._outbox: "queue.Queue" = queue.Queue(maxsize=max_queued)
        self._outbox.put(pb.StreamScansRequest(start=start))
        self._call = stub.StreamScans(self._requests(), metadata=metadata)
        self._closed = False
        self.keyframes: List = []
        try:
            first = next(self._call)
        except grpc.RpcError as e:
            raise _raised(e) from None
        if not first.HasField("started"):
            raise WaymarkError(grpc.StatusCode.INTERNAL, "the server did not answer `start`")
        self.info = first.started  # SessionInfo: next_sequence says where to resume

    def _requests(self):
        while True:
            item = self._outbox.get()
            if item is None:
                return
            yield item

    def send(self, scan) -> None:
        if self._closed:
            raise WaymarkError(grpc.StatusCode.FAILED_PRECONDITION, "the session is closed")
        self._outbox.put(pb.StreamScansRequest(scan=scan))

    def send_gnss(self, fix) -> None:
        self._outbox.put(pb.StreamScansRequest(gnss=fix))

    def next_ack(self) -> Optional[Ack]:
        """The next acknowledgement; None when the stream ended."""
        try:
            for reply in self._call:
                if reply.HasField("ack"):
                    return Ack.of(reply.ack)
                if reply.HasField("keyframe"):
                    self.keyframes.append(reply.keyframe)
        except grpc.RpcError as e:
            raise _raised(e) from None
        return None

    def add_scan(self, scan) -> Ack:
        self.send(scan)
        ack = self.next_ack()
        if ack is None:
            raise WaymarkError(grpc.StatusCode.UNAVAILABLE, "the stream ended before the ack")
        return ack

    def close(self) -> List[Ack]:
        """Half-closes and returns the acknowledgements not read yet; raises
        WaymarkError when the call ended with an error."""
        rest: List[Ack] = []
        if not self._closed:
            self._closed = True
            self._outbox.put(None)
            while (ack := self.next_ack()) is not None:
                rest.append(ack)
        return rest

    def cancel(self) -> None:
        self._closed = True
        self._call.cancel()

    def __enter__(self) -> "StreamSession":
        return self

    def __exit__(self, kind, value, trace) -> None:
        if kind is None:
            self.close()
        else:
            self.cancel()


class Client:
    """waymarkd at `address` (host:port) with an API key. Plaintext unless
    `root_certificates` (the server's CA, PEM bytes) is given; with
    `certificate_chain` and `private_key` too it is mutual TLS."""

    def __init__(self, address: str, key: str, root_certificates: Optional[bytes] = None,
                 certificate_chain: Optional[bytes] = None, private_key: Optional[bytes] = None,
                 timeout_s: float = 60.0):
        if root_certificates is None:
            self._channel = grpc.insecure_channel(address)
        else:
            credentials = grpc.ssl_channel_credentials(root_certificates, private_key,
                                                       certificate_chain)
            self._channel = grpc.secure_channel(address, credentials)
        self.stub = pb_grpc.MapServiceStub(self._channel)
        self.metadata = (("authorization", "Bearer " + key),)
        self.timeout_s = timeout_s

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _unary(self, method, request):
        try:
            return method(request, metadata=self.metadata, timeout=self.timeout_s)
        except grpc.RpcError as e:
            raise _raised(e) from None

    def open_map(self, name: str):
        """The MapInfo of that map, created when there is none."""
        try:
            return self._unary(self.stub.GetMap, pb.GetMapRequest(name=name))
        except WaymarkError as e:
            if e.code != grpc.StatusCode.NOT_FOUND:
                raise
        try:
            return self._unary(self.stub.CreateMap, pb.CreateMapRequest(name=name))
        except WaymarkError as e:
            if e.code != grpc.StatusCode.ALREADY_EXISTS:  # made meanwhile by another client
                raise
            return self._unary(self.stub.GetMap, pb.GetMapRequest(name=name))

    def list_maps(self) -> Sequence:
        return list(self._unary(self.stub.ListMaps, pb.ListMapsRequest()).maps)

    def open_session(self, map_name: str, session: str, profile: str = "spinning",
                     device: str = "") -> StreamSession:
        """Starts a StreamScans call for the session (created, or resumed after
        its last durable scan: see `info.next_sequence`)."""
        start = pb.SessionStart(map=map_name, session=session, profile=profile, device=device)
        return StreamSession(self.stub, self.metadata, start)

    def close_session(self, map_name: str, session: str):
        return self._unary(self.stub.CloseSession,
                           pb.CloseSessionRequest(map=map_name, session=session))
