"""Regenerate docs/img/live_session.png from a session recorded over loopback.

Run: ``.venv/bin/python docs/make_live_figures.py``. A pyigtl peer on
127.0.0.1 streams a simulated insertion (biological preset, synthetic
transverse frames) to :class:`needlebend.live.LiveService`; the figure is
drawn from the recorded session folder only (``messages.csv``,
``frames.csv``, ``images/``), the way a user would look at a recording.
"""

from __future__ import annotations

import json
import socket
import tempfile
import time
from pathlib import Path

from needlebend.plotting import plt  # selects the Agg backend
import numpy as np
import pyigtl

from needlebend.imaging.io import read_plus_metafile
from needlebend.experiments.simulator import simulate_insertion
from needlebend.live import LinkSpec, LiveConfig, LiveService, StreamReader, read_session
from needlebend.model.lumped import LumpedModel
from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.imaging.synthetic import TransverseScene, transverse_frame

OUT = Path(__file__).parent / "img" / "live_session.png"
SP = 0.1e-3
AXIS_PX = (48.0, 40.0)
ORIGIN = np.array([-20.0, 5.0, 30.0])


def record(folder: Path):
    p = PRESETS["biological"]
    depths = np.arange(0, 141) * 1e-3
    ins = simulate_insertion(p.needle, nominal_tissue(p), depths)
    cfg = LiveConfig(LumpedModel(p.needle, 50), tip_load=p.tip_load, depth_axis=(0.0, 1.0, 0.0))
    svc = LiveService(cfg, LinkSpec("server", "127.0.0.1", 0), session=folder).start()
    scene = TransverseScene(shape_px=(128, 192), pixel_spacing_m=SP)
    rng = np.random.default_rng(4)
    w = None
    sock = socket.create_connection(("127.0.0.1", svc.source.port), timeout=5.0)
    reader = StreamReader()
    try:
        for j, d in enumerate(depths):
            visible = 0.0 if j in (70, 71) else 1.0  # two frames without the needle: held and flagged
            img, w = transverse_frame(scene, (AXIS_PX[0] * SP + ins.tip_lateral[j], AXIS_PX[1] * SP), rng, visible, w)
            m = np.eye(4)
            m[:3, 0], m[:3, 1], m[:3, 2] = [0.1, 0, 0], [0, 0, -0.1], [0, 1.0, 0]
            m[:3, 3] = ORIGIN + [0, d * 1e3, 0]
            tr = np.eye(4)
            tr[1, 3] = d * 1e3
            sock.sendall(pyigtl.TransformMessage(tr, timestamp=j, device_name="NeedleToReference").pack()
                         + pyigtl.ImageMessage(img[None], ijk_to_world_matrix=m, world_coordinate_system="ras",
                                               timestamp=j, device_name="Image_Reference").pack())
            end = time.monotonic() + 5.0
            got = False
            while not got and time.monotonic() < end:
                reader.feed(sock.recv(1 << 20))
                got = any(f["device_name"] == "NeedlebendStatus" for f, _ in reader.messages())
    finally:
        sock.close()
        svc.stop()
    return ins


def main():
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "session"
        ins = record(folder)
        s = read_session(folder)
        depth = s.column("depth_m") * 1e3
        tracked = s.column("tracked_deflection_m") * 1e3
        tip = s.column("tip_r_mm") - (ORIGIN[0] + 0.1 * AXIS_PX[0])
        held = s.column("held") > 0
        lat = s.column("latency_s") * 1e3
        paths = [json.loads(r["payload"]) for r in s.messages if r["direction"] == "out" and r["type"] == "POLYDATA"]
        snap = {}
        for r in s.messages:
            if r["direction"] == "out" and r["type"] == "POLYDATA":
                pts = np.array(json.loads(r["payload"]))
                snap[round(float(r["igtl_timestamp_s"]))] = pts
        frame = read_plus_metafile(s.images[100])
        fr = s.frames[100]

    fig = plt.figure(figsize=(11, 6.2))
    ax0 = fig.add_subplot(2, 2, 1)
    ax0.imshow(frame.frames[0], cmap="gray", extent=(0, 19.2, 12.8, 0))
    x_mm = float(fr["tracked_deflection_m"]) * 1e3 + AXIS_PX[0] * 0.1
    ax0.plot([x_mm], [AXIS_PX[1] * 0.1], "+", color="tab:orange", ms=14, mew=2, label="tracked centre")
    ax0.axvline(AXIS_PX[0] * 0.1, color="tab:blue", lw=0.8, ls="--", label="unbent axis")
    ax0.set_title(f"Image_Reference at {float(fr['depth_m']) * 1e3:.0f} mm (recorded frame)")
    ax0.set_xlabel("lateral (mm)")
    ax0.set_ylabel("depth in image (mm)")
    ax0.legend(loc="lower right", fontsize=8)

    ax1 = fig.add_subplot(2, 2, 2)
    ax1.plot(ins.depth * 1e3, ins.tip_lateral * 1e3, color="k", lw=2, label="true tip (simulator)")
    for k, c in ((30, "tab:red"), (60, "tab:purple"), (100, "tab:green")):
        if k in snap:
            pts = snap[k]
            ax1.plot(pts[:, 1] - ORIGIN[1], pts[:, 0] - (ORIGIN[0] + 0.1 * AXIS_PX[0]), color=c, lw=1,
                     label=f"PredictedPath published at {k} mm")
    ax1.plot(depth[~held], tip[~held], ".", ms=3, color="tab:orange", label="PredTipToReference")
    ax1.plot(depth[held], tip[held], "x", color="tab:red", ms=7, label="held (no needle in frame)")
    ax1.set_xlabel("insertion depth (mm)")
    ax1.set_ylabel("tip deflection (mm)")
    ax1.set_title("What Slicer receives (RAS mm, from messages.csv)")
    ax1.legend(fontsize=7)

    ax2 = fig.add_subplot(2, 2, 3)
    err = tip - np.interp(depth, ins.depth * 1e3, ins.tip_lateral * 1e3)
    ax2.plot(depth, err, color="tab:orange", label="published tip - truth")
    ax2.plot(depth, tracked - np.interp(depth, ins.depth * 1e3, ins.tip_lateral * 1e3), ".", ms=2, color="0.5",
             label="tracked - truth")
    ax2.axhspan(-0.5, 0.5, color="tab:green", alpha=0.1, label="±0.5 mm")
    ax2.set_ylim(-0.8, 0.8)
    ax2.set_xlabel("insertion depth (mm)")
    ax2.set_ylabel("error (mm)")
    ax2.legend(fontsize=7)

    ax3 = fig.add_subplot(2, 2, 4)
    ax3.plot(depth, lat, ".", ms=3)
    ax3.set_xlabel("insertion depth (mm)")
    ax3.set_ylabel("IMAGE received -> published (ms)")
    ax3.set_title(f"service latency (192x128 frames), median {np.nanmedian(lat):.1f} ms")
    fig.tight_layout()
    OUT.parent.mkdir(exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT} ({len(paths)} paths)")


if __name__ == "__main__":
    main()
