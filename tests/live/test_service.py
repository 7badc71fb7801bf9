"""The live service over loopback (127.0.0.1, ephemeral ports; every wait bounded): links, recording, replay, CLI."""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time

import click
import numpy as np
import pytest
import pyigtl
from click.testing import CliRunner

from needlebend.cli import live as cli_live
from needlebend.experiments.presets import nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.imaging.io import read_plus_metafile
from needlebend.live import HEADER, LinkSpec, LiveService, NdArrayMessage, StreamReader, decode_message, read_session
from _scene import (
    AXIS_R, ORIGIN_MM, PRESET, WAIT, Frames, config, depth_msg, image_msg, pyigtl_server, status_dict, wait_until,
)


@pytest.fixture(scope="module")
def truth():
    depths = np.arange(0, 141) * 1e-3
    return simulate_insertion(PRESET.needle, nominal_tissue(PRESET), depths)


class RawPeer:
    """A plain-socket OpenIGTLink peer (to send bytes pyigtl would never send)."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=WAIT)
        self.reader = StreamReader()

    def send(self, data: bytes):
        self.sock.sendall(data)

    def receive(self, device: str, timeout=WAIT):
        """The next message from ``device`` (decoded), or None after ``timeout``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for fields, body in self.reader.messages():
                if fields["device_name"] == device:
                    return decode_message(fields, body)
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                data = self.sock.recv(1 << 20)
            except socket.timeout:
                return None
            if not data:
                return None
            self.reader.feed(data)
        return None

    def close(self):
        self.sock.close()



def test_simulated_insertion_end_to_end_over_pyigtl(truth, tmp_path):
    """A short insertion through a pyigtl server: every frame answered, recorded, tip in the image plane."""
    srv, port = pyigtl_server()
    svc = LiveService(config(), LinkSpec("client", "127.0.0.1", port, 0.02, 0.2), session=tmp_path / "s")
    svc.start()
    frames = Frames()
    tips = []
    js = range(20, 60, 2)
    try:
        assert wait_until(srv.is_connected)
        for j in js:
            d, ts = truth.depth[j], 1000.0 + 0.2 * j
            srv.send_message(depth_msg(d, ts), wait=True)
            srv.send_message(image_msg(frames(truth.tip_lateral[j]), d, ts), wait=True)
            st = srv.wait_for_message("NeedlebendStatus", timeout=WAIT)
            assert st is not None and status_dict(st.string)["held"] == "0", f"frame {j}"
            tip = srv.wait_for_message("PredTipToReference", timeout=WAIT)
            tips.append((d, tip.matrix[:3, 3].copy()))
    finally:
        svc.stop()
        srv.stop()
    d = np.array([t[0] for t in tips])
    tip = np.array([t[1] for t in tips])
    np.testing.assert_allclose(tip[:, 1] - ORIGIN_MM[1], d * 1e3, atol=1e-4)
    assert np.max(np.abs(tip[:, 0] - AXIS_R - np.interp(d, truth.depth, truth.tip_lateral) * 1e3)) < 1.0
    assert svc.stats["frames_processed"] == len(js) and svc.stats["malformed"] == 0
    session = read_session(tmp_path / "s")
    assert len(session.images) == len(js) and len(session.frames) == len(js)
    paths = [r for r in session.messages if r["direction"] == "out" and r["type"] == "POLYDATA"]
    assert paths and len(json.loads(paths[-1]["payload"])) > 100


def test_polydata_and_status_on_a_separate_publish_server(truth):
    srv, port = pyigtl_server()
    sink = LinkSpec("server", "127.0.0.1", 0)
    svc = LiveService(config(), LinkSpec("client", "127.0.0.1", port, 0.02, 0.2), sink=sink).start()
    frames = Frames(seed=3)
    viewer = RawPeer(svc.sink.port)
    try:
        assert wait_until(srv.is_connected) and svc.sink.wait_connected(WAIT)
        for j in range(0, 60, 2):
            d = truth.depth[j]
            srv.send_message(depth_msg(d, j), wait=True)
            srv.send_message(image_msg(frames(truth.tip_lateral[j]), d, j), wait=True)
            assert viewer.receive("NeedlebendStatus") is not None
        srv.send_message(depth_msg(truth.depth[60], 60), wait=True)
        srv.send_message(image_msg(frames(truth.tip_lateral[60]), truth.depth[60], 60), wait=True)
        point = viewer.receive("PredictedTip")  # published in this order: tip, point, path, status
        path = viewer.receive("PredictedPath")
    finally:
        viewer.close()
        svc.stop()
        srv.stop()
    assert path is not None and len(path.lines) == 1 and len(path.lines[0]) == len(path.points) > 100
    a = path.points[:, 1] - ORIGIN_MM[1]
    assert a.min() == pytest.approx(0.0, abs=1e-3) and a.max() == pytest.approx(140.0, abs=1e-3)
    assert point is not None and np.asarray(point.positions).size == 3


# ---------------------------------------------------------------------- disconnects
def test_client_reconnects_with_backoff_after_peer_leaves(truth):
    srv, port = pyigtl_server()
    svc = LiveService(config(), LinkSpec("client", "127.0.0.1", port, 0.02, 0.16)).start()
    frames = Frames(seed=5)
    try:
        assert wait_until(srv.is_connected)
        srv.send_message(depth_msg(0.03, 1.0), wait=True)
        srv.send_message(image_msg(frames(truth.tip_lateral[30]), 0.03, 1.0), wait=True)
        assert srv.wait_for_message("NeedlebendStatus", timeout=WAIT) is not None
        srv.stop()
        assert wait_until(lambda: svc.stats["disconnects"] >= 1)
        assert wait_until(lambda: len(svc.source.reconnect_delays) >= 4)  # nobody there: backing off
        delays = svc.source.reconnect_delays[:4]
        assert delays == [0.02, 0.04, 0.08, 0.16]
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        srv = pyigtl.OpenIGTLinkServer(port=port, local_server=True)  # the peer returns on the same port
        for s, h in old.items():
            signal.signal(s, h)
        assert wait_until(lambda: svc.stats["connections"] >= 2)
        assert wait_until(srv.is_connected)
        srv.send_message(depth_msg(0.031, 2.0), wait=True)
        srv.send_message(image_msg(frames(truth.tip_lateral[31]), 0.031, 2.0), wait=True)
        st = srv.wait_for_message("NeedlebendStatus", timeout=WAIT)
        assert st is not None and status_dict(st.string)["held"] == "0"
    finally:
        svc.stop()
        srv.stop()
    assert svc.stats["frames_processed"] == 2


def test_server_mode_accepts_a_new_peer_after_one_leaves(truth):
    svc = LiveService(config(), LinkSpec("server", "127.0.0.1", 0)).start()
    frames = Frames(seed=6)
    try:
        for k in range(2):
            peer = RawPeer(svc.source.port)
            assert svc.source.wait_connected(WAIT)
            peer.send(depth_msg(0.04, k).pack() + image_msg(frames(truth.tip_lateral[40]), 0.04, k).pack())
            assert peer.receive("NeedlebendStatus") is not None
            peer.close()
            assert wait_until(lambda: svc.stats["disconnects"] >= k + 1)
    finally:
        svc.stop()
    assert svc.stats["connections"] == 2 and svc.stats["frames_processed"] == 2


# ---------------------------------------------------------------------- malformed messages
def _raw(mtype: str, device: str, body: bytes, crc: int | None = None, version: int = 1) -> bytes:
    from pyigtl.messages import CRC64

    return HEADER.pack(version, mtype.encode(), device.encode(), 0, 0, len(body), CRC64(body) if crc is None else crc) + body


def test_malformed_and_unknown_messages_are_skipped(truth, tmp_path):
    svc = LiveService(config(), LinkSpec("server", "127.0.0.1", 0), session=tmp_path / "s").start()
    frames = Frames(seed=7)
    try:
        peer = RawPeer(svc.source.port)
        good = depth_msg(0.05, 1.0).pack()
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF  # body byte changed, CRC now wrong
        peer.send(bytes(bad_crc))
        peer.send(_raw("WHATEVER", "Foo", b"\x00" * 17))  # unknown type
        peer.send(_raw("NDARRAY", "InsertionDepth", b"\x0b\x01\x00\x05" + b"\x00" * 8))  # 5 doubles announced, 1 sent
        peer.send(_raw("STRING", "InsertionDepth", struct.pack("> H H", 3, 4) + b"deep"))  # not a number
        peer.send(_raw("IMAGE", "Image_Reference", b"\x00" * 10))  # IMAGE body too short
        held = peer.receive("NeedlebendStatus")  # the undecodable IMAGE is answered: held, with the reason
        assert held is not None and status_dict(held.string)["held"] == "1"
        assert "undecodable image" in status_dict(held.string)["reason"]
        peer.send(good + image_msg(frames(truth.tip_lateral[50]), 0.05, 1.0).pack())
        st = peer.receive("NeedlebendStatus")
        assert st is not None and status_dict(st.string)["held"] == "0"
        assert svc.stats["unknown"] == 1 and svc.stats["malformed"] == 4
        # a header that is not OpenIGTLink at all: the stream is out of step, the link is reopened
        peer.send(b"GET / HTTP/1.1\r\n" * 4)
        assert wait_until(lambda: svc.stats["disconnects"] >= 1)
        peer.close()
        peer = RawPeer(svc.source.port)
        peer.send(depth_msg(0.051, 2.0).pack() + image_msg(frames(truth.tip_lateral[51]), 0.051, 2.0).pack())
        assert peer.receive("NeedlebendStatus") is not None
        peer.close()
    finally:
        svc.stop()
    assert svc.stats["frames_processed"] == 3 and svc.stats["frames_held"] == 1
    skipped = [r for r in read_session(tmp_path / "s").messages if r["type"] == "SKIPPED"]
    assert len(skipped) == 5 and any("CRC" in r["payload"] for r in skipped)


def test_frames_faster_than_processing_drop_the_stale_ones(truth):
    svc = LiveService(config(queue_frames=2), LinkSpec("server", "127.0.0.1", 0)).start()
    frames = Frames(shape=(480, 640), seed=9)
    burst = [image_msg(frames(truth.tip_lateral[30]), 0.03, 10.0 + k).pack() for k in range(30)]
    try:
        peer = RawPeer(svc.source.port)
        peer.send(depth_msg(0.03, 10.0).pack() + b"".join(burst))
        assert wait_until(lambda: svc.stats["frames_received"] == 30)
        assert wait_until(lambda: svc.stats["frames_processed"] + svc.stats["frames_dropped"] == 30)
        peer.close()
    finally:
        svc.stop()
    s = svc.stats
    assert s["frames_dropped"] > 0 and s["frames_processed"] + s["frames_dropped"] == 30
    assert s["frames_processed"] >= 1


# ---------------------------------------------------------------------- killed process, replay
_CHILD = """
import sys, time
from needlebend.live import LinkSpec, LiveConfig, LiveService
from needlebend.model.lumped import LumpedModel
from needlebend.experiments.presets import PRESETS
p = PRESETS["biological"]
cfg = LiveConfig(LumpedModel(p.needle, 50), tip_load=p.tip_load, depth_axis=(0.0, 1.0, 0.0))
svc = LiveService(cfg, LinkSpec("server", "127.0.0.1", 0), session=sys.argv[1]).start()
print(svc.source.port, flush=True)
time.sleep(60)
"""


def test_killed_service_leaves_a_readable_recording(truth, tmp_path):
    folder = tmp_path / "killed"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(folder)], stdout=subprocess.PIPE, text=True)
    try:
        line = child.stdout.readline()  # the port; the child exits by itself after 60 s at worst
        port = int(line)
        peer = RawPeer(port)
        frames = Frames(seed=10)
        n = 12
        for j in range(30, 30 + n):
            peer.send(depth_msg(truth.depth[j], j).pack() + image_msg(frames(truth.tip_lateral[j]), truth.depth[j], j).pack())
            assert peer.receive("NeedlebendStatus") is not None
        time.sleep(0.3)  # let the recorder write the last entries (flushed, not closed)
        peer.close()
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(WAIT)
        child.stdout.close()
    session = read_session(folder)
    assert len(session.images) == n
    for p in session.images:
        assert read_plus_metafile(p).frames.shape == (1, 128, 192)
    assert len(session.frames) == n
    depth = session.column("depth_m")
    np.testing.assert_allclose(depth, truth.depth[30 : 30 + n])
    outs = [r for r in session.messages if r["direction"] == "out" and r["type"] == "STRING"]
    assert len(outs) == n


def test_replay_feeds_a_recorded_session_back(truth, tmp_path):
    folder = tmp_path / "rec"
    svc = LiveService(config(), LinkSpec("server", "127.0.0.1", 0), session=folder).start()
    frames = Frames(seed=11)
    try:
        peer = RawPeer(svc.source.port)
        for j in range(40, 50):
            peer.send(depth_msg(truth.depth[j], j).pack() + image_msg(frames(truth.tip_lateral[j]), truth.depth[j], j).pack())
            assert peer.receive("NeedlebendStatus") is not None
        peer.close()
    finally:
        svc.stop()
    # replay into a fresh service through the command line
    svc2 = LiveService(config(queue_frames=20), LinkSpec("server", "127.0.0.1", 0)).start()
    try:
        group = click.Group()
        cli_live.register(group)
        res = CliRunner().invoke(group, ["replay", str(folder), "--to", f"127.0.0.1:{svc2.source.port}", "--fast"])
        assert res.exit_code == 0, res.output
        assert wait_until(lambda: svc2.stats["frames_processed"] + svc2.stats["frames_dropped"] == 10)
    finally:
        svc2.stop()
    assert svc2.stats["frames_received"] == 10 and svc2.stats["malformed"] == 0
    assert read_session(folder).images  # the source session is untouched


# ---------------------------------------------------------------------- units and errors
def test_depth_from_string_and_force_gives_virtual_sensor(truth):
    svc = LiveService(config(), LinkSpec("server", "127.0.0.1", 0)).start()
    frames = Frames(seed=12)
    try:
        peer = RawPeer(svc.source.port)
        j = 60
        ft = NdArrayMessage(np.array([0.0, -0.2, 0.0, -0.01, 0.0, 0.0]), timestamp=j, device_name="ForceTorque")
        dep = pyigtl.StringMessage(f"{truth.depth[j] * 1e3:.3f}", timestamp=j, device_name="InsertionDepth")
        peer.send(ft.pack() + dep.pack() + image_msg(frames(truth.tip_lateral[j]), truth.depth[j], j).pack())
        vs = peer.receive("VirtualSensorTip")
        st = status_dict(peer.receive("NeedlebendStatus").string)
        peer.close()
    finally:
        svc.stop()
    assert vs is not None and np.isfinite(float(vs.string))
    assert float(st["depth_mm"]) == pytest.approx(60.0) and "virtual_sensor_mm" in st


@pytest.mark.parametrize(
    "args, needle",
    [
        (["serve", "--gauge", "18", "--tip-load-n", "1.4", "--connect", "127.0.0.1:x"], "--connect"),
        (["serve", "--gauge", "18", "--tip-load-n", "1.4", "--connect", "1:2", "--listen", "3"], "together"),
        (["serve", "--gauge", "18", "--tip-load-n", "0"], "non-zero"),
        (["serve", "--gauge", "18", "--tip-load-n", "600"], "--tip-load-n must be in [-517.5, 517.5] N"),
        (["serve", "--gauge", "18", "--tip-load-n", "1e308"], "--tip-load-n"),
        (["serve", "--gauge", "18", "--tip-load-n", "1.4", "--connect", ""], "--connect"),
        (["serve", "--gauge", "18", "--tip-load-n", "1.4", "--connect", "127.0.0.1:0"], "--connect: port"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--image-device", "X" * 25], "--image-device: device name must be 1-20"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--planned-path-device", ""], "--planned-path-device: device name"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--axis-px", "1"], "--axis-px"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--probe", "fixed", "--axis-px", "1,2"], "--probe-depth-mm"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--probe", "fixed", "--probe-depth-mm", "40"], "--axis-px"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--probe-depth-mm", "40"], "--probe fixed"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--probe", "fixed", "--probe-depth-mm", "900",
          "--axis-px", "1,2"], "--probe-depth-mm"),
        (["replay", "/nonexistent-session", "--to", "127.0.0.1:1"], "not a needlebend session"),
        (["serve", "--gauge", "18", "--tip-load-n", "1", "--deflection-sd-mm", "0"], "--deflection-sd-mm"),
    ],
)
def test_cli_usage_errors_exit_2(args, needle):
    group = click.Group()
    cli_live.register(group)
    res = CliRunner().invoke(group, args)
    assert res.exit_code == 2, res.output
    assert needle in res.output


def test_cli_serve_refuses_a_non_empty_session(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    group = click.Group()
    cli_live.register(group)
    res = CliRunner().invoke(group, ["serve", "--gauge", "18", "--tip-load-n", "1.4", "--listen", "127.0.0.1:0",
                                     "--session", str(tmp_path), "--duration-s", "0.2"])
    assert res.exit_code == 2 and "not empty" in res.output
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_cli_serve_runs_and_records(tmp_path):
    group = click.Group()
    cli_live.register(group)
    res = CliRunner().invoke(group, ["serve", "--gauge", "18", "--tip-load-n", "1.4", "--listen", "127.0.0.1:0",
                                     "--session", str(tmp_path / "s"), "--duration-s", "0.3"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "s" / "messages.csv").exists()
