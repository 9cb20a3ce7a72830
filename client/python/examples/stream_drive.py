#!/usr/bin/python3
"""Streams a scan folder (e.g. `waymark simulate ... --out drive`) to waymarkd
through the Python client and prints one JSON object, like `waymark stream`.

    waymark simulate --scene urban --sensor hdl32 --trajectory loop --length-m 60 --out drive
    stream_drive.py --server 127.0.0.1:50051 --key "$WAYMARK_KEY" --map site drive \
        --poses drive-poses.txt

--poses writes the acknowledged poses (T_map_sensor) in KITTI's layout, one
3x4 row-major matrix a line, at full double precision.
--rate HZ sends as a sensor would (a thread sends, this one reads the acks).
--imu FILE sends IMU samples (imu.txt; imu_calib.txt read from beside it), each
scan the samples since the one before, as `waymark stream --imu` does.
"""

import argparse
import json
import os
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from waymark_client import Client, ImuFeed, WaymarkError, read_scan_folder  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder")
    parser.add_argument("--server", required=True, help="host:port")
    parser.add_argument("--key", default=os.environ.get("WAYMARK_KEY", ""),
                        help="API key (default: WAYMARK_KEY)")
    parser.add_argument("--map", required=True)
    parser.add_argument("--session", help="default: the folder's name")
    parser.add_argument("--profile", default="spinning")
    parser.add_argument("--rate", type=float, default=0.0, help="scans a second (0: lockstep)")
    parser.add_argument("--poses", help="write the acknowledged poses here (KITTI layout)")
    parser.add_argument("--imu", help="IMU samples (imu.txt), imu_calib.txt beside it")
    args = parser.parse_args()
    if not args.key:
        print("stream_drive.py: no API key: give --key or set WAYMARK_KEY", file=sys.stderr)
        return 2
    session_name = args.session or os.path.basename(os.path.normpath(args.folder))
    scans = list(read_scan_folder(args.folder))
    imu = ImuFeed.from_files(args.imu) if args.imu else None

    acks = []
    latency_s = []
    behind_max_s = 0.0
    with Client(args.server, args.key) as client:
        client.open_map(args.map)
        calibration = imu.calibration if imu else None
        with client.open_session(args.map, session_name, args.profile, imu=calibration) as session:
            first = session.info.next_sequence
            todo = scans[first:]
            if imu:
                # A resumed call's first samples follow the last scan the session holds.
                previous = scans[first - 1].timestamp_s if 0 < first <= len(scans) else None
                for scan in todo:
                    scan.imu.extend(imu.between(previous, scan.timestamp_s))
                    previous = scan.timestamp_s
            sent_at = [0.0] * len(todo)
            due_at = [0.0] * len(todo)
            t0 = time.monotonic()

            def send_all() -> None:
                for k, scan in enumerate(todo):
                    due_at[k] = t0 + (k / args.rate if args.rate > 0 else 0.0)
                    if args.rate > 0:
                        time.sleep(max(0.0, due_at[k] - time.monotonic()))
                    sent_at[k] = time.monotonic()
                    session.send(scan)

            if args.rate > 0:
                sender = threading.Thread(target=send_all)
                sender.start()
                for k in range(len(todo)):
                    ack = session.next_ack()
                    if ack is None:
                        break
                    now = time.monotonic()
                    acks.append(ack)
                    latency_s.append(now - sent_at[k])
                    behind_max_s = max(behind_max_s, now - due_at[k])
                sender.join()
            else:
                for scan in todo:
                    sent = time.monotonic()
                    acks.append(session.add_scan(scan))
                    latency_s.append(time.monotonic() - sent)
    if args.poses:
        with open(args.poses, "w") as out:
            for ack in acks:
                out.write(" ".join(repr(v) for row in ack.pose[:3] for v in row) + "\n")
    latency_s.sort()
    median_ms = 1000.0 * latency_s[len(latency_s) // 2] if latency_s else 0.0
    summary = {"session": session_name, "scans": len(scans), "acked": len(acks),
               "durable": sum(a.durable for a in acks),
               "keyframes": sum(a.keyframe for a in acks),
               "ms_per_scan_median": median_ms, "behind_max_s": behind_max_s,
               "imu": imu is not None}
    if imu:
        summary["imu_frames"] = sum(a.imu_used for a in acks)
        summary["imu_flagged_frames"] = sum(bool(a.imu_problem) for a in acks)
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except WaymarkError as e:
        print(f"stream_drive.py: {e}", file=sys.stderr)
        sys.exit(1)
    except (OSError, ValueError) as e:  # a file that cannot be read, or is malformed
        print(f"stream_drive.py: {e}", file=sys.stderr)
        sys.exit(2)
