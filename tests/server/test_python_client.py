#!/usr/bin/python3
"""The Python client against a real waymarkd on 127.0.0.1: the same simulated
scans streamed once by the C++ client (`waymark stream --poses`) and once by
the Python client (client/python/examples/stream_drive.py), each into a map of
its own, come back with the same poses.

Tolerance: odometry is deterministic (the same scan bytes in the same order
give the same poses) and each map has one session, so nothing but the pose
files' text differs: `waymark stream` writes KITTI's %.9e (10 significant
digits, so at most 5e-10 relative, 5e-8 m at 100 m), the Python side repr().
1e-6 (metres for translations, unitless for rotation entries) is 20 times
that rounding and four orders of magnitude under any real divergence of two
odometry runs (centimetres). A wrong payload (points dropped, xyz and
intensity mixed up, per-point times lost) moves poses by far more.

    test_python_client.py WAYMARK WAYMARKD CLIENT_PYTHON_DIR STUBS_DIR WORK_DIR
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

TOLERANCE = 1e-6


def run(*args, **kwargs) -> str:
    done = subprocess.run(args, capture_output=True, text=True, timeout=600, **kwargs)
    if done.returncode != 0:
        sys.exit(f"FAILED: {' '.join(args)}\n{done.stderr}")
    return done.stdout


def read_poses(path):
    with open(path) as f:
        return [[float(v) for v in line.split()] for line in f if line.strip()]


def start_server(waymarkd, store):
    server = subprocess.Popen([waymarkd, "--grpc", "127.0.0.1:0", "--store", store,
                               "--drain-seconds", "3"],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = server.stdout.readline()
    if not line.startswith("port "):
        server.kill()
        sys.exit(f"FAILED: waymarkd did not start: {line!r}")
    return server, "127.0.0.1:" + line.split()[1]


def main() -> int:
    waymark, waymarkd, client_dir, stubs_dir, work = sys.argv[1:6]
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    drive = os.path.join(work, "drive")
    run(waymark, "simulate", "--scene", "urban", "--sensor", "hdl32", "--trajectory", "loop",
        "--length-m", "120", "--frames", "20", "--seed", "3", "--out", drive, "--json")
    store = "sqlite:" + os.path.join(work, "store.db")
    key = json.loads(run(waymark, "admin", "create-key", "--store", store, "--tenant", "acme",
                         "--role", "ingest", "--json"))["key"]

    server, address = start_server(waymarkd, store)
    try:
        cpp_poses = os.path.join(work, "cpp-poses.txt")
        py_poses = os.path.join(work, "python-poses.txt")
        cpp = json.loads(run(waymark, "stream", "--server", address, "--key", key, "--map",
                             "by-cpp", "--session", "drive", drive, "--poses", cpp_poses,
                             "--json"))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([stubs_dir, client_dir]))
        example = os.path.join(client_dir, "examples", "stream_drive.py")
        py = json.loads(run("/usr/bin/python3", example, "--server", address, "--key", key,
                            "--map", "by-python", "--session", "drive", drive, "--poses",
                            py_poses, env=env))
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            drained = server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
            drained = None
    failures = []
    if drained != 0:
        failures.append(f"waymarkd did not drain and exit 0 on SIGTERM (exit {drained})")
    if cpp["acked"] != 20 or py["acked"] != 20:
        failures.append(f"acked: C++ {cpp['acked']}, Python {py['acked']}, expected 20 each")
    if py["keyframes"] < 2:
        failures.append(f"only {py['keyframes']} keyframes from the Python stream")
    a, b = read_poses(cpp_poses), read_poses(py_poses)
    if len(a) != len(b) or len(a) != 20:
        failures.append(f"{len(a)} C++ poses, {len(b)} Python poses")
    worst = max((abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra, rb)), default=0.0)
    travelled = max((abs(r[3]) + abs(r[7]) for r in a), default=0.0)
    if worst > TOLERANCE:
        failures.append(f"poses differ by up to {worst:.3g} (tolerance {TOLERANCE})")
    if travelled < 5.0:
        failures.append(f"the drive moved only {travelled:.2f} m: nothing was compared")
    print(json.dumps({"scans": len(a), "max_pose_difference": worst,
                      "python_ms_per_scan_median": py["ms_per_scan_median"],
                      "cpp_ms_per_scan_median": cpp["ms_per_scan_median"]}))
    for f in failures:
        print("FAILED:", f, file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
