#!/usr/bin/env python3
"""Soak test of the live node: 8 cameras x 30 Hz x 6 people for 10 minutes, with a fault schedule.

Starts ``lifter_node`` (multi-person, tracking) in its own process and plays a synthetic crowd
(``rumpl make-bag --people 6``'s generator; its clip is repeated with stamps that keep
counting) into it over Fast DDS in real time, with these faults at fixed fractions of the run:

* ``dropout``: one camera stops publishing for 5 s, then comes back;
* ``camera_info``: one camera publishes an invalid camera_info (``K`` all zero: rejected, the
  previous calibration kept) for 2 s;
* ``time_jump``: the stamps jump 10 s back and go on from there;
* ``bad_messages``: for 2 s one camera's messages carry NaN keypoints, confidences above 1 and,
  once, 1,000 detections.

Prints sets sent and skeleton messages received, sets lost outside and inside the fault
windows, the node's drop counters from ``/diagnostics`` at the end, the latency from publishing
the last camera message of a set to receiving its skeletons (p50 / p99), the node's RSS at
start (after 30 s) and at the end, and its CPU time between the two as a share of one core.
Targets: no set lost outside the faults, RSS growth under 5%, p99 under 25 ms.
``--write-docs FILE`` fills the ``soak`` block.

    python bench/soak.py [--minutes 10] [--cameras 8] [--people 6] [--fps 30] [--write-docs docs/sync.md]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_block import Report, stamp, write_block
from live_node import StreamPlayer, ros_environment, start_lifter_node

#: Fault name -> (start, duration) as fractions of the run.
FAULTS = {"dropout": (0.2, None), "camera_info": (0.35, None), "time_jump": (0.5, None), "bad_messages": (0.7, None)}
FAULT_SECONDS = {"dropout": 5.0, "camera_info": 2.0, "time_jump": 2.0, "bad_messages": 2.0}


#: More node parameters (``name:=value``), from ``RUMPL_SOAK_PARAMS`` (space-separated), for A/B runs.
EXTRA_PARAMS = os.environ.get("RUMPL_SOAK_PARAMS", "").split()

def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _scene(cameras: int, people: int, seed: int):
    from rumpl_ros.bag.synthetic import SyntheticBagConfig, synthesize_scene

    scene = synthesize_scene(SyntheticBagConfig(frames=600, cameras=cameras, people=people, seed=seed))
    return scene.cameras, scene.people_pixels, scene.people_confidence  # (F, V, N, 17, 2), (F, V, N, 17)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _fault_at(t_s: float, total_s: float) -> str:
    for name, (start, _) in FAULTS.items():
        if start * total_s <= t_s < start * total_s + FAULT_SECONDS[name] + 1.0:  # + 1 s to settle
            return name
    return ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the run")
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--people", type=int, default=6)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write-docs", nargs="+", default=[], metavar="FILE",
                    help="fill the <!-- soak:begin --> ... <!-- soak:end --> block of these files")
    args = ap.parse_args()
    ros_environment()
    from msg_adapters import detections2d_to_keypoints_cloud
    from rumpl_ros.bag.messages import camera_info_message
    from rumpl_ros.types import Detections2D

    cams, px, conf = _scene(args.cameras, args.people, args.seed)
    clip = px.shape[0]
    tmp = Path(tempfile.mkdtemp())
    node = start_lifter_node(cams, tmp, "/soak", camera_info=True, stdout=subprocess.DEVNULL,
                             stderr=open(tmp / "node.log", "w"),  # noqa: SIM115
                             params=["diagnostics_period_s:=1.0", "multi_person.enabled:=true",
                                     "tracking.enabled:=true", "world_up:=0,0,1", *EXTRA_PARAMS])
    player = StreamPlayer("rumpl_soak_player", cams, "/soak", camera_info=True)
    factory, pubs, infos = player.factory, player.keypoints, player.infos
    sent_ns: dict[int, tuple[int, str]] = {}  # stamp -> (publish time, fault window or "")
    latencies: list[float] = []
    quiet: list[float] = []  # latencies of sets outside the fault windows
    faulty: list[float] = []
    received: set[int] = set()
    diag: dict[str, str] = {}

    def on_skeleton(msg) -> None:
        s = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if s in sent_ns and s not in received:
            received.add(s)
            latencies.append((time.time_ns() - sent_ns[s][0]) / 1e6)
            (quiet if not sent_ns[s][1] else faulty).append(latencies[-1])

    def on_diagnostics(msg) -> None:
        for status in msg.status:
            for kv in status.values:
                diag[f"{status.name.split(': ')[-1]}/{kv.key}"] = kv.value

    player.subscribe("/soak/skeletons", "sensor_msgs/msg/PointCloud2", on_skeleton)
    player.subscribe("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", on_diagnostics, depth=10)
    player.wait_for_node(90.0)
    total_s = args.minutes * 60.0
    frames = int(total_s * args.fps)
    period = 1.0 / args.fps
    base_ns, shift_ns = time.time_ns(), 0
    rss_start = 0
    cpu_start = (0.0, 0.0)  # (node CPU seconds, monotonic seconds) when the RSS was first read
    t0 = t_next = time.monotonic()
    t_first = time.time_ns()
    bad_sent = False
    for f in range(frames):
        t_s = f * period
        fault = _fault_at(t_s, total_s)
        if fault == "time_jump" and shift_ns == 0:  # 10 s back, off by half a frame so no stamp repeats
            shift_ns = -10 * 10**9 + int(period * 0.5e9)
        stamp_ns = base_ns + int(t_s * 1e9) + shift_ns
        k = f % clip
        if f % int(args.fps) == 0:
            for v, (c, pub) in enumerate(zip(cams, infos, strict=True)):
                info = camera_info_message(factory, c, stamp_ns)
                if fault == "camera_info" and v == 1:
                    info.k = [0.0] * 9
                pub.publish(info)
        for v, (c, pub) in enumerate(zip(cams, pubs, strict=True)):
            if fault == "dropout" and v == 2 and t_s < FAULTS["dropout"][0] * total_s + FAULT_SECONDS["dropout"]:
                continue
            p, q = px[k, v].copy(), conf[k, v].copy()
            if fault == "bad_messages" and v == 3:
                p[:, :3] = np.nan
                q[:, 3:6] = 1.5
                if not bad_sent:
                    bad_sent = True
                    p = np.repeat(p[:1], 1000, axis=0) + np.random.default_rng(f).normal(0, 5, (1000, 17, 2))
                    q = np.repeat(np.clip(q[:1], 0, 1), 1000, axis=0)
            pub.publish(detections2d_to_keypoints_cloud(Detections2D(stamp_ns, c.frame_id, p, np.clip(q, 0, 1.5)),
                                                        factory))
        sent_ns[stamp_ns] = (time.time_ns(), fault)
        if rss_start == 0 and time.monotonic() - t0 > min(30.0, total_s / 4):
            rss_start = _rss_kib(node.pid)
            cpu_start = (_cpu_s(node.pid), time.monotonic())
        t_next += period
        player.spin_until(t_next)
    player.spin_for(3.0)
    rss_end = _rss_kib(node.pid)
    cpu_share = (_cpu_s(node.pid) - cpu_start[0]) / max(time.monotonic() - cpu_start[1], 1e-9)
    node.terminate()
    rc = node.wait(timeout=20)
    player.close()

    lost_at = sorted((sent - t_first) / 1e9 for s, (sent, fault) in sent_ns.items() if not fault and s not in received)
    lost_out = len(lost_at)
    lost_in = sum(1 for s, (_, fault) in sent_ns.items() if fault and s not in received)
    def pct(values: list[float], q: float) -> float:
        return float(np.percentile(values, q)) if values else float("nan")

    report = Report()
    report(stamp("python bench/soak.py " + " ".join(sys.argv[1:])))
    report()
    report(f"{args.cameras} cameras x {args.fps:.0f} Hz x {args.people} people for {args.minutes:g} min; faults: "
           + ", ".join(f"{n} at {s:.0%}" for n, (s, _) in FAULTS.items()))
    report()
    report("| measure | value | target |\n|---|---|---|")
    report(f"| sets sent / with skeletons received | {len(sent_ns)} / {len(received)} | |")
    report(f"| sets lost outside the fault windows | {lost_out} | 0 |")
    report(f"| sets lost inside the fault windows | {lost_in} | |")
    if lost_at:
        report(f"| when the ones outside were sent, s after the start (first 12) | "
               f"{', '.join(f'{t:.1f}' for t in lost_at[:12])} | |")
    report(f"| latency last input -> skeletons outside the faults, p50 / p99 ms | {pct(quiet, 50):.1f} / "
           f"{pct(quiet, 99):.1f} | p99 < 25 |")
    report(f"| the same inside the fault windows (a silent camera is waited for until sync.deadline_s) | "
           f"{pct(faulty, 50):.1f} / {pct(faulty, 99):.1f} | |")
    growth = 100.0 * (rss_end - rss_start) / max(rss_start, 1)
    report(f"| node RSS at {min(30.0, total_s / 4):.0f} s / at the end, MiB | {rss_start / 1024:.0f} / "
           f"{rss_end / 1024:.0f} ({growth:+.1f}%) | growth < 5% |")
    report(f"| node CPU from then to the end, share of one core | {100 * cpu_share:.0f}% | |")
    report(f"| node exit status on SIGTERM | {rc} | 0 |")
    keys = ("synchroniser/messages_dropped", "synchroniser/time_jumps", "lifter/sets_limited",
            "lifter/lift_latency_p99_ms")
    causes = sorted(k for k, v in diag.items() if ("drop" in k or "lost" in k or "limited" in k or "over_cap" in k)
                    and k not in keys and v not in ("0", "0.0"))
    report("\nnode counters at the end (/diagnostics): " + ", ".join(f"{k} {diag.get(k, '?')}" for k in keys))
    report("\ndrops by cause (the non-zero /diagnostics counters): "
           + (", ".join(f"{k} {diag[k]}" for k in causes) or "none"))
    if args.write_docs:
        write_block(args.write_docs, "soak", report.lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
