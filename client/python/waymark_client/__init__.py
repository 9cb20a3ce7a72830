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

A sensor with an IMU opens its session with the calibration and sends each
scan with the samples since the previous one:

    imu = ImuFeed.from_files("walk/imu.txt")   # imu_calib.txt beside it
    with client.open_session("site", "walk", "solid-state", imu=imu.calibration) as session:
        previous = None
        for scan in read_scan_folder("walk"):
            scan.imu.extend(imu.between(previous, scan.timestamp_s))
            previous = scan.timestamp_s
            ack = session.add_scan(scan)        # ack.imu_flags says what the odometry did

Failures raise WaymarkError with the server's status code and message.
"""

from __future__ import annotations

import array
import bisect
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
    # With an IMU: what the odometry did with the scan's samples ("imu_used",
    # ...; docs/imu.md), why it went on without them, and how many it took.
    imu_flags: List[str] = field(default_factory=list)
    imu_problem: str = ""
    imu_samples: int = 0

    @staticmethod
    def of(message) -> "Ack":
        m = list(message.pose.m)
        pose = [m[4 * r:4 * r + 4] for r in range(4)] if len(m) == 16 else \
            [[1.0 if r == c else 0.0 for c in range(4)] for r in range(4)]
        return Ack(message.sequence, message.durable, message.duplicate, message.keyframe,
                   message.failed, message.error, pose, list(message.imu_flags),
                   message.imu_problem, message.imu_samples)

    @property
    def imu_used(self) -> bool:
        """The scan's odometry took its prior from the IMU."""
        return "imu_used" in self.imu_flags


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


# ---------------------------------------------------------------- an IMU from disk

def _imu_line_error(path: str, line: int, problem: str) -> ValueError:
    return ValueError(f"{path}: line {line}: {problem}")


def _imu_lines(path: str):
    """(line number, fields) of the file's lines that hold something; '#' starts a comment."""
    with open(path) as f:
        for number, text in enumerate(f, start=1):
            fields = text.split("#", 1)[0].split()
            if fields:
                yield number, fields


def _imu_numbers(path: str, line: int, fields: Sequence[str]) -> List[float]:
    try:
        return [float(v) for v in fields]
    except ValueError:
        raise _imu_line_error(path, line, f"not a number in {' '.join(fields)!r}") from None


def read_imu_samples(path: str) -> List:
    """imu.txt (the CLI contract): one sample a line, t ax ay az gx gy gz, on
    the IMU's clock, in its own frame. What is well-formed but bad as data
    (NaN, repeated stamps) is kept: the server judges and flags it."""
    samples = []
    for line, fields in _imu_lines(path):
        if len(fields) != 7:
            raise _imu_line_error(path, line, f"{len(fields)} values, expected 7: t ax ay az gx gy gz")
        t, ax, ay, az, gx, gy, gz = _imu_numbers(path, line, fields)
        samples.append(pb.ImuSample(timestamp_s=t, accel_mps2=pb.ImuVector(x=ax, y=ay, z=az),
                                    gyro_radps=pb.ImuVector(x=gx, y=gy, z=gz)))
    return samples


_CALIBRATION_SCALARS = ("time_offset_s", "rate_hz", "accel_noise_density",
                        "gyro_noise_density", "accel_random_walk", "gyro_random_walk",
                        "accel_range_mps2", "gyro_range_radps")


def read_imu_calibration(path: str):
    """imu_calib.txt as an ImuCalibration: T_lidar_imu (row-major 3x4) and the
    scalar keys; the server checks what the values may be."""
    calibration = pb.ImuCalibration()
    has_pose = False
    for line, fields in _imu_lines(path):
        key, values = fields[0], _imu_numbers(path, line, fields[1:])
        if key == "T_lidar_imu":
            if len(values) != 12:
                raise _imu_line_error(path, line, f"T_lidar_imu needs 12 numbers, got {len(values)}")
            calibration.lidar_from_imu.m.extend(values + [0.0, 0.0, 0.0, 1.0])
            has_pose = True
        elif key in _CALIBRATION_SCALARS:
            if len(values) != 1:
                raise _imu_line_error(path, line, f"{key} takes one number")
            setattr(calibration, key, values[0])
        else:
            raise _imu_line_error(path, line, f"unknown key {key!r}")
    if not has_pose:
        raise ValueError(f"{path}: no T_lidar_imu line (the IMU's pose in the LiDAR frame)")
    return calibration


class ImuFeed:
    """An IMU's samples handed out scan by scan as `waymark stream --imu`
    hands them out: a scan stamped T gets those in [T_prev, T) on the IMU's
    clock (T + time_offset_s), the first scan of a call the last second."""

    def __init__(self, samples: Sequence, calibration):
        self.samples = list(samples)
        self.calibration = calibration
        self._stamps = [s.timestamp_s for s in self.samples]

    @staticmethod
    def from_files(imu_txt: str, calib_txt: Optional[str] = None) -> "ImuFeed":
        calib_txt = calib_txt or os.path.join(os.path.dirname(imu_txt), "imu_calib.txt")
        return ImuFeed(read_imu_samples(imu_txt), read_imu_calibration(calib_txt))

    def between(self, previous_scan_s: Optional[float], scan_s: float) -> List:
        offset = self.calibration.time_offset_s
        end = scan_s + offset
        begin = end - 1.0 if previous_scan_s is None else previous_scan_s + offset
        return self.samples[bisect.bisect_left(self._stamps, begin):
                            bisect.bisect_left(self._stamps, end)]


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
                     device: str = "", imu=None) -> StreamSession:
        """Starts a StreamScans call for the session (created, or resumed after
        its last durable scan: see `info.next_sequence`). `imu`, an
        ImuCalibration (read_imu_calibration), says the scans carry IMU samples."""
        start = pb.SessionStart(map=map_name, session=session, profile=profile, device=device)
        if imu is not None:
            start.imu.CopyFrom(imu)
        return StreamSession(self.stub, self.metadata, start)

    def close_session(self, map_name: str, session: str):
        return self._unary(self.stub.CloseSession,
                           pb.CloseSessionRequest(map=map_name, session=session))
