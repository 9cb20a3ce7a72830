#!/usr/bin/python3
"""The Python client against a real waymarkd on 127.0.0.1: the same simulated
scans streamed once by the C++ client (`waymark stream --poses`) and once by
the Python client (client/python/examples/stream_drive.py), each into a map of
its own, come back with the same poses; and a simulated hand-held l515 walk
with its IMU streamed both ways (`waymark stream --imu`, stream_drive.py
--imu) comes back with the same poses and the same frames on the IMU's prior,
which holds only when the Python client hands out the same samples a scan.
A malformed imu_calib.txt is refused by the Python side naming file and line.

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
WALK_FRAMES = 40


def run(*args, **kwargs) -> str:
    done = subprocess.run(args, capture_output=True, text=True, timeout=600, **kwargs)
    if done.returncode != 0:
        sys.exit(f"FAILED: {' '.join(args)}\n{done.stderr}")
    return done.stdout


def read_poses(path):
    with open(path) as f:
        return [[float(v) for v in line.split()] for line in f if line.strip()]


def compare_poses(failures, what, a, b, frames):
    """Largest difference between two pose files' entries; failures noted."""
    if len(a) != len(b) or len(a) != frames:
        failures.append(f"{what}: {len(a)} C++ poses, {len(b)} Python poses, expected {frames}")
    worst = max((abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra, rb)), default=0.0)
    if worst > TOLERANCE:
        failures.append(f"{what}: poses differ by up to {worst:.3g} (tolerance {TOLERANCE})")
    return worst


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
    walk = os.path.join(work, "walk")
    run(waymark, "simulate", "--scene", "indoor", "--sensor", "l515", "--trajectory", "random",
        "--length-m", "80", "--frames", str(WALK_FRAMES), "--seed", "12", "--imu", "200",
        "--out", walk, "--json")
    imu = os.path.join(walk, "imu.txt")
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
        cpp_walk_poses = os.path.join(work, "cpp-walk-poses.txt")
        py_walk_poses = os.path.join(work, "python-walk-poses.txt")
        walk_args = ["--server", address, "--key", key, "--session", "walk", "--profile",
                     "solid-state", "--imu", imu, walk]
        cpp_walk = json.loads(run(waymark, "stream", "--map", "walk-by-cpp", "--poses",
                                  cpp_walk_poses, "--json", *walk_args))
        py_walk = json.loads(run("/usr/bin/python3", example, "--map", "walk-by-python",
                                 "--poses", py_walk_poses, *walk_args, env=env))
        bad_calib = os.path.join(work, "bad-imu")
        os.makedirs(bad_calib)
        shutil.copy(imu, bad_calib)
        with open(os.path.join(bad_calib, "imu_calib.txt"), "w") as f:
            f.write("T_lidar_imu 1 0 0 0 0 1 0 0 0 0 1 0\nrate_hz fast\n")
        refused = subprocess.run(["/usr/bin/python3", example, "--map", "walk-bad", "--server",
                                  address, "--key", key, "--imu",
                                  os.path.join(bad_calib, "imu.txt"), walk],
                                 capture_output=True, text=True, timeout=120, env=env)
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
    a = read_poses(cpp_poses)
    worst = compare_poses(failures, "drive", a, read_poses(py_poses), 20)
    travelled = max((abs(r[3]) + abs(r[7]) for r in a), default=0.0)
    if travelled < 5.0:
        failures.append(f"the drive moved only {travelled:.2f} m: nothing was compared")

    walk_worst = compare_poses(failures, "walk with its IMU", read_poses(cpp_walk_poses),
                               read_poses(py_walk_poses), WALK_FRAMES)
    # After the filter's start-up (10 LiDAR-only frames and the first) every
    # frame takes the IMU's prior; the same count both ways means the same
    # samples reached the same scans.
    if cpp_walk.get("imu_frames", 0) < WALK_FRAMES - 12:
        failures.append(f"only {cpp_walk.get('imu_frames')} C++ walk frames on the IMU")
    if py_walk.get("imu_frames") != cpp_walk.get("imu_frames") or \
            py_walk.get("imu_flagged_frames") != cpp_walk.get("imu_flagged_frames"):
        failures.append(f"IMU frames: C++ {cpp_walk.get('imu_frames')} "
                        f"(flagged {cpp_walk.get('imu_flagged_frames')}), Python "
                        f"{py_walk.get('imu_frames')} (flagged {py_walk.get('imu_flagged_frames')})")
    if refused.returncode != 2 or "imu_calib.txt: line 2" not in refused.stderr:
        failures.append(f"a malformed imu_calib.txt: exit {refused.returncode}, "
                        f"stderr {refused.stderr.strip()!r}")
    print(json.dumps({"scans": len(a), "max_pose_difference": worst,
                      "walk_frames": WALK_FRAMES, "walk_imu_frames": py_walk.get("imu_frames"),
                      "walk_max_pose_difference": walk_worst,
                      "python_ms_per_scan_median": py["ms_per_scan_median"],
                      "cpp_ms_per_scan_median": cpp["ms_per_scan_median"]}))
    for f in failures:
        print("FAILED:", f, file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
