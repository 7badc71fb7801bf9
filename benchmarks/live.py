"""Latency of the live service: IMAGE received -> prediction published, over loopback.

A peer on 127.0.0.1 streams 640x480 transverse frames (synthetic B-mode, the
needle following a simulated insertion) with a depth TRANSFORM at 30 frames/s
to :class:`needlebend.live.LiveService` (server mode, ephemeral port) and reads
the publications back. The service tracks with the streaming tracker
(:class:`needlebend.imaging.transverse.Tracker`, one ``update`` per frame). Reported:

* service latency: from the moment the IMAGE message is completely received
  to the moment the last prediction message of that frame has been handed to
  the socket (the service's own clock), median and 99th percentile;
* round trip seen by the peer: IMAGE sent -> status received;
* frames dropped (stale) and publications missing;
* with ``--soak-s``: resident memory (VmRSS) sampled every 10 s, and its
  growth between the first sample after warm-up and the end.

Usage::

    python benchmarks/live.py                 # 20 s at 30 fps, no recording
    python benchmarks/live.py --record        # also record the session (images too)
    python benchmarks/live.py --soak-s 600    # the 10-minute soak

Loopback only; every wait is bounded; the run stops by itself.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import threading
import time

import numpy as np
import pyigtl

from needlebend.experiments.simulator import simulate_insertion
from needlebend.live import LinkSpec, LiveConfig, LiveService, StreamReader
from needlebend.model.lumped import LumpedModel
from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.imaging.synthetic import TransverseScene, transverse_frame

SP = 0.1e-3
AXIS_PX = (320.0, 120.0)


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def frames_for(deflections, n_distinct: int, seed: int = 1):
    """``n_distinct`` 640x480 frames along the deflections (cycled by the sender)."""
    scene = TransverseScene(shape_px=(480, 640), pixel_spacing_m=SP)
    rng = np.random.default_rng(seed)
    w = None
    idx = np.linspace(0, len(deflections) - 1, n_distinct).round().astype(int)
    out = []
    for i in idx:
        img, w = transverse_frame(scene, (AXIS_PX[0] * SP + deflections[i], AXIS_PX[1] * SP), rng, 1.0, w)
        out.append(img)
    return idx, out


def matrix(depth_m):
    m = np.eye(4)
    m[:3, 0] = [0.1, 0, 0]
    m[:3, 1] = [0, 0, -0.1]
    m[:3, 2] = [0, 1.0, 0]
    m[:3, 3] = [-32.0, depth_m * 1e3, 20.0]
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="Streaming time (without --soak-s).")
    ap.add_argument("--soak-s", type=float, default=None, help="Soak: stream this long and watch the memory.")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--record", action="store_true", help="Record the session to a temporary folder.")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--nice", type=int, default=None,
                    help="Nice value of the service's threads only (Linux; below 0 needs root): the peer keeps its own.")
    a = ap.parse_args(argv)
    seconds = a.soak_s if a.soak_s is not None else a.seconds

    preset = PRESETS["biological"]
    depths = np.arange(0, 141) * 1e-3
    ins = simulate_insertion(preset.needle, nominal_tissue(preset), depths)
    idx, imgs = frames_for(ins.tip_lateral, 30)
    cfg = LiveConfig(LumpedModel(preset.needle, 50), tip_load=preset.tip_load, depth_axis=(0.0, 1.0, 0.0))
    tmp = tempfile.mkdtemp(prefix="needlebend-bench-") if a.record else None
    nice0 = os.getpriority(os.PRIO_PROCESS, 0)
    if a.nice is not None:  # Linux: a thread's nice value is its own, inherited by the threads it starts
        os.setpriority(os.PRIO_PROCESS, 0, a.nice)
    svc = LiveService(cfg, LinkSpec("server", "127.0.0.1", 0), session=None if tmp is None else os.path.join(tmp, "s"))
    svc.start()
    if a.nice is not None:
        os.setpriority(os.PRIO_PROCESS, 0, max(nice0, a.nice))
    sock = socket.create_connection(("127.0.0.1", svc.source.port), timeout=5.0)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sent_at: dict[float, float] = {}
    round_trip: list[float] = []
    statuses = [0]
    stop = threading.Event()

    def receive():
        reader = StreamReader()
        sock.settimeout(0.2)
        while not stop.is_set():
            try:
                data = sock.recv(1 << 20)
            except socket.timeout:
                continue
            except OSError:
                return
            if not data:
                return
            reader.feed(data)
            for fields, _body in reader.messages():
                if fields["device_name"] == "NeedlebendStatus":
                    statuses[0] += 1
                    t0 = sent_at.pop(round(fields["timestamp"], 3), None)
                    if t0 is not None:
                        round_trip.append(time.perf_counter() - t0)

    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    period = 1.0 / a.fps
    n_sent = 0
    mem = []
    start = time.perf_counter()
    next_mem = start + 10.0
    try:
        while True:
            now = time.perf_counter()
            if now - start >= seconds:
                break
            # forth and back through the insertion (in, then out): the needle moves continuously, as in a
            # real stream (a jump back to the surface every cycle would make the tracker reacquire each time)
            cyc = n_sent % (2 * len(imgs) - 2)
            k = cyc if cyc < len(imgs) else 2 * len(imgs) - 2 - cyc
            d = depths[idx[k]]
            ts = round(1e6 + n_sent * period, 3)
            tr = np.eye(4)
            tr[1, 3] = d * 1e3
            data = pyigtl.TransformMessage(tr, timestamp=ts, device_name="NeedleToReference").pack()
            data += pyigtl.ImageMessage(imgs[k][None], ijk_to_world_matrix=matrix(d), world_coordinate_system="ras",
                                        timestamp=ts, device_name="Image_Reference").pack()
            sent_at[ts] = time.perf_counter()
            sock.sendall(data)
            n_sent += 1
            if now >= next_mem:
                mem.append(rss_mb())
                next_mem += 10.0
            sleep = start + n_sent * period - time.perf_counter()
            if sleep > 0:
                time.sleep(sleep)
        time.sleep(0.5)
    finally:
        stop.set()
        sock.close()
        svc.stop()
        rx.join(2.0)
    lat = np.array(svc.latencies) * 1e3
    rt = np.array(round_trip) * 1e3
    result = {
        "frames_sent": n_sent,
        "fps": a.fps,
        "frame_px": [640, 480],
        "service_latency_ms": {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99)), "max": float(lat.max()),
                               "first_frame": float(lat[0]), "max_after_first": float(lat[1:].max()) if lat.size > 1 else None,
                               "frames_over_30ms": int((lat > 30.0).sum())},
        "round_trip_ms": {"median": float(np.median(rt)), "p99": float(np.percentile(rt, 99))} if rt.size else None,
        "frames_processed": svc.stats["frames_processed"],
        "frames_dropped": svc.stats["frames_dropped"],
        "statuses_received": statuses[0],
        "publish_failed": svc.stats["publish_failed"],
        "refits": svc.stats["refits"],
        "recorded_to": tmp,
        "rss_mb": mem,
        "rss_growth_mb": (mem[-1] - mem[1]) if len(mem) >= 3 else None,
        "target_median_ms": 5.0,
        "target_p99_ms": 15.0,
    }
    if a.json:
        print(json.dumps(result))
    else:
        s = result["service_latency_ms"]
        print(f"{n_sent} frames of 640x480 at {a.fps:g} fps over loopback")
        print(f"service latency (IMAGE received -> prediction published): median {s['median']:.2f} ms, "
              f"p99 {s['p99']:.2f} ms, max {s['max']:.2f} ms (targets: median <= 5 ms, p99 <= 15 ms)")
        after = "n/a" if s["max_after_first"] is None else f"{s['max_after_first']:.1f} ms"
        print(f"first frame (whole-frame needle search) {s['first_frame']:.1f} ms; max after it {after}; "
              f"{s['frames_over_30ms']} frames over 30 ms")
        if rt.size:
            print(f"peer round trip (IMAGE sent -> status received): median {result['round_trip_ms']['median']:.2f} ms, "
                  f"p99 {result['round_trip_ms']['p99']:.2f} ms")
        print(f"processed {result['frames_processed']}, dropped {result['frames_dropped']}, "
              f"statuses received {statuses[0]}, publish failures {result['publish_failed']}, refits {result['refits']}")
        if mem:
            print(f"RSS every 10 s (MB): {', '.join(f'{m:.0f}' for m in mem)}; growth after warm-up: "
                  f"{result['rss_growth_mb'] if result['rss_growth_mb'] is not None else 'n/a'}")
    ok = np.median(lat) <= 5.0 and np.percentile(lat, 99) <= 15.0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
