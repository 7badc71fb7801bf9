"""The live service against an OpenIGTLink peer that is not pyigtl (tests/live/raw_peer.py).

Each test is a regression test of a defect seen with real peers (issue 12):
timestamps left at 0, names with bytes after the NUL, a flapping server,
overload bursts, a second client, undecodable images, SIGTERM.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import raw_peer
from needlebend.experiments.presets import nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.live import Inputs, LinkSpec, LiveService, read_session
from _scene import PRESET, WAIT, Frames, config, image_matrix, wait_until


@pytest.fixture(scope="module")
def truth():
    depths = np.arange(0, 141) * 1e-3
    return simulate_insertion(PRESET.needle, nominal_tissue(PRESET), depths)


def serve(**kw):
    cfg = kw.pop("cfg", None) or config()
    return LiveService(cfg, LinkSpec("server", "127.0.0.1", 0), **kw).start()


# ---------------------------------------------------------------------- item 4: timestamps
def test_zero_timestamps_pair_each_frame_with_the_latest_depth(truth, caplog):
    """The reference library leaves timestamps at 0: the frame must get the newest depth, not the oldest."""
    svc = serve()
    frames = Frames(seed=21)
    try:
        peer = raw_peer.Peer(svc.source.port)
        with caplog.at_level(logging.INFO, logger="needlebend.live"):
            for k, d in enumerate(np.arange(10, 141, 10) * 1e-3):
                peer.send(raw_peer.depth_transform(d, timestamp=0.0))
                if k % 4 == 3 or d >= 0.140:  # a frame now and then, all with timestamp 0
                    j = int(round(d * 1e3))
                    peer.send(raw_peer.image(frames(truth.tip_lateral[j]), image_matrix(d), timestamp=0.0))
                    st = peer.receive("NeedlebendStatus")
                    assert st is not None
                    assert float(st.status["depth_mm"]) == pytest.approx(d * 1e3, abs=1e-3)
                    assert st.status["pairing"] == "arrival"
        peer.close()
    finally:
        svc.stop()
    said = [r for r in caplog.records if "depth pairing" in r.getMessage()]
    assert len(said) == 1 and "are 0" in said[0].getMessage()  # said once, with the reason


def _depth(inputs, d, ts, t):
    class M:  # a decoded TRANSFORM
        matrix = np.eye(4)
    M.matrix = np.eye(4)
    M.matrix[1, 3] = d * 1e3
    inputs.apply(M, "TRANSFORM", "NeedleToReference", ts, t)


@pytest.mark.parametrize("case", ["backwards", "far"])
def test_untrustworthy_timestamps_fall_back_to_arrival(case):
    inputs = Inputs(config())
    now = time.time()
    if case == "backwards":  # the sender's clock jumps back between depth messages
        stamps = [now, now + 0.1, now - 50.0, now - 49.9]
    else:  # a sender clock a day off this computer's
        stamps = [now - 86400 + 0.1 * k for k in range(4)]
    for k, ts in enumerate(stamps):
        _depth(inputs, 0.010 * (k + 1), ts, t=float(k))
    frame_ts = stamps[0]  # by timestamp this would pair with the first depth (10 mm)
    d = inputs.depth_at(frame_ts, 3.5, inputs.frame_stamp(frame_ts))
    assert d == pytest.approx(0.040) and inputs.rule == "arrival"
    # a depth that arrived after the frame is not used for it
    assert inputs.depth_at(frame_ts, 1.5, (False, "")) == pytest.approx(0.020)


def test_trusted_timestamps_still_interpolate():
    inputs = Inputs(config())
    now = time.time()
    for k in range(4):
        _depth(inputs, 0.010 * (k + 1), now + k, t=float(k))
    assert inputs.depth_at(now + 1.5, 3.5, inputs.frame_stamp(now + 1.5)) == pytest.approx(0.025)
    assert inputs.rule == "timestamp"


# ---------------------------------------------------------------------- item 9: names after NUL
def test_names_with_bytes_after_the_nul_keep_the_link(truth):
    svc = serve()
    frames = Frames(seed=22)
    try:
        peer = raw_peer.Peer(svc.source.port)
        peer.send(raw_peer.depth_transform(0.05, device=b"NeedleToReference\0\xaa\xbb"))
        peer.send(raw_peer.image(frames(truth.tip_lateral[50]), image_matrix(0.05), device=b"Image_Reference\0\x01\xff"))
        st = peer.receive("NeedlebendStatus")
        peer.close()
    finally:
        svc.stop()
    assert st is not None and float(st.status["depth_mm"]) == pytest.approx(50.0)
    assert svc.stats["disconnects"] <= 1 and svc.stats["malformed"] == 0


# ---------------------------------------------------------------------- item 5: back-off
def test_a_flapping_server_is_met_with_back_off():
    """A server that accepts and drops at once: every such connection backs off (before: 20 000 in 3 s)."""
    flap = raw_peer.FlappingServer(max_seconds=10.0)
    svc = LiveService(config(), LinkSpec("client", "127.0.0.1", flap.port, 0.02, 0.16)).start()
    try:
        time.sleep(1.5)
    finally:
        svc.stop()
        flap.stop()
    n = len(flap.accepted)
    # 0.02 + 0.04 + 0.08 + 0.16 + 0.16 ... : at most ~12 attempts in 1.5 s
    assert 3 <= n <= 14, f"{n} connections in 1.5 s"
    delays = svc.source.reconnect_delays
    assert delays[:4] == [0.02, 0.04, 0.08, 0.16] and max(delays) == 0.16  # doubling, capped
    gaps = np.diff(flap.accepted)
    assert np.all(gaps[3:] >= 0.12)  # after the ramp, never faster than the cap allows
    kinds = [e[1] for e in svc.events]
    assert kinds.count("connected") == n and kinds.count("disconnected") == n  # one line per change of state


def test_a_missing_server_is_reported_once_while_backing_off():
    import socket as _s

    s = _s.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there
    svc = LiveService(config(), LinkSpec("client", "127.0.0.1", port, 0.01, 0.04)).start()
    try:
        assert wait_until(lambda: len(svc.source.reconnect_delays) >= 6)
    finally:
        svc.stop()
    assert [e[1] for e in svc.events].count("retrying") == 1


# ---------------------------------------------------------------------- item 6: overload burst
def test_an_overload_burst_loses_no_row_silently(truth, tmp_path):
    svc = serve(session=tmp_path / "s", max_pending_images=4)
    frames = Frames(seed=23)
    imgs = [frames(truth.tip_lateral[40 + k % 20]) for k in range(20)]
    n = 400
    try:
        peer = raw_peer.Peer(svc.source.port)
        burst = b"".join(raw_peer.depth_transform(0.04 + 1e-5 * k) + raw_peer.image(imgs[k % 20], image_matrix(0.04))
                         for k in range(n))
        peer.send(burst)
        assert wait_until(lambda: svc.stats["frames_received"] == n, timeout=30)
        assert wait_until(lambda: svc.stats["frames_processed"] + svc.stats["frames_dropped"] == n, timeout=30)
        peer.close()
    finally:
        svc.stop()
    s = svc.stats
    session = read_session(tmp_path / "s")
    rows = session.messages
    images_in = [r for r in rows if r["direction"] == "in" and r["type"] == "IMAGE"]
    depth_in = [r for r in rows if r["direction"] == "in" and r["type"] == "TRANSFORM"]
    drops = [r for r in rows if r["direction"] == "drop"]
    status_out = [r for r in rows if r["direction"] == "out" and r["device"] == "NeedlebendStatus"]
    assert s["frames_dropped"] > 0  # it was an overload
    assert len(images_in) == n and len(depth_in) == n  # every received message has its row
    assert len(drops) == s["frames_dropped"]  # every drop has its row
    assert len(session.frames) == s["frames_processed"] == len(status_out)
    not_recorded = [r for r in images_in if r["payload"].startswith("not recorded")]
    assert len(session.images) + len(not_recorded) == n
    assert not list((tmp_path / "s" / "images").glob(".*part*"))


def test_rows_that_cannot_be_queued_are_counted_in_a_lost_row(tmp_path):
    from needlebend.live import Recorder

    rec = Recorder(tmp_path / "r", max_rows=5)

    class Slow:
        def __init__(self, w):
            self.w = w

        def writerow(self, row):
            time.sleep(0.01)
            self.w.writerow(row)

    rec._msg = Slow(rec._msg)
    for k in range(60):
        rec.message("in", "STRING", "X", float(k), str(k))
    rec.close()
    rows = read_session(tmp_path / "r").messages
    lost = [r for r in rows if r["direction"] == "lost"]
    kept = [r for r in rows if r["direction"] == "in"]
    assert rec.lost > 0 and lost
    assert len(kept) + sum(int(r["payload"].split()[0]) for r in lost) == 60


# ---------------------------------------------------------------------- item 7: undecodable IMAGE
def test_an_undecodable_image_is_answered_held_with_a_reason(truth):
    svc = serve()
    frames = Frames(seed=24)
    try:
        peer = raw_peer.Peer(svc.source.port)
        peer.send(raw_peer.depth_transform(0.05) + raw_peer.image(frames(truth.tip_lateral[50]), image_matrix(0.05)))
        assert peer.receive("NeedlebendStatus").status["held"] == "0"
        good = raw_peer.image(frames(truth.tip_lateral[50]), image_matrix(0.05))
        peer.send(good[:58] + good[58:-1] + b"\x00")  # one pixel changed: CRC mismatch
        st = peer.receive("NeedlebendStatus")
        tip = peer.receive("PredTipToReference", timeout=0.5)
        peer.close()
    finally:
        svc.stop()
    assert st is not None and st.status["held"] == "1" and "CRC" in st.status["reason"]
    assert svc.stats["frames_held"] == 1 and svc.stats["malformed"] == 1


# ---------------------------------------------------------------------- item 10: a second client
def test_a_second_client_is_refused_clearly_while_one_is_served(truth):
    svc = serve()
    frames = Frames(seed=25)
    try:
        first = raw_peer.Peer(svc.source.port)
        first.send(raw_peer.depth_transform(0.05) + raw_peer.image(frames(truth.tip_lateral[50]), image_matrix(0.05)))
        assert first.receive("NeedlebendStatus") is not None
        second = raw_peer.Peer(svc.source.port)
        refusal = second.receive("NeedlebendStatus")
        assert refusal is not None and refusal.status["refused"] == "1" and "another client" in refusal.status["reason"]
        assert second.closed_by_peer()
        second.close()
        first.send(raw_peer.depth_transform(0.051) + raw_peer.image(frames(truth.tip_lateral[51]), image_matrix(0.051)))
        assert first.receive("NeedlebendStatus").status["held"] == "0"  # the first is still served
        first.close()
    finally:
        svc.stop()
    assert svc.stats["refused"] == 1 and svc.stats["connections"] == 1


def test_a_new_client_never_inherits_the_last_fit(truth):
    svc = serve()
    frames = Frames(seed=26)
    try:
        a = raw_peer.Peer(svc.source.port)
        for j in range(20, 60, 2):
            a.send(raw_peer.depth_transform(truth.depth[j]) +
                   raw_peer.image(frames(truth.tip_lateral[j]), image_matrix(truth.depth[j])))
            last = a.receive("NeedlebendStatus")
        assert last.status["basis"] == "model" and int(last.status["observations"]) > 5
        a.close()
        assert wait_until(lambda: svc.stats["disconnects"] >= 1)
        b = raw_peer.Peer(svc.source.port)
        b.send(raw_peer.depth_transform(0.030) + raw_peer.image(frames(truth.tip_lateral[30]), image_matrix(0.030)))
        st = b.receive("NeedlebendStatus")
        b.close()
    finally:
        svc.stop()
    assert st.status["observations"] == "0" and st.status["basis"] == "measured" and st.status["k0"] == "nan"
    assert float(st.status["depth_mm"]) == pytest.approx(30.0)


# ---------------------------------------------------------------------- items 7 and 11: the command line
def _free_port() -> int:
    import socket as _s

    s = _s.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_serve_shows_link_events_on_the_console_without_recording():
    import threading

    import click
    from click.testing import CliRunner

    from needlebend.cli import live as cli_live

    group = click.Group()
    cli_live.register(group)
    port = _free_port()
    out = {}

    def run():
        out["res"] = CliRunner().invoke(group, ["serve", "--gauge", "18", "--tip-load-n", "1.4", "--listen",
                                                f"127.0.0.1:{port}", "--no-record", "--duration-s", "1.5"])

    t = threading.Thread(target=run)
    t.start()
    try:
        peer = None
        end = time.monotonic() + WAIT
        while peer is None and time.monotonic() < end:
            try:
                peer = raw_peer.Peer(port)
            except OSError:
                time.sleep(0.05)
        assert peer is not None
        peer.send(b"GET / HTTP/1.1\r\n" * 4)  # not OpenIGTLink: a link error
        assert peer.closed_by_peer()
        peer.close()
    finally:
        t.join(WAIT + 5)
    res = out["res"]
    assert res.exit_code == 0, res.output
    assert "connected: server link on port" in res.output
    assert "error: header" in res.output and "disconnected: server link" in res.output


_SERVE = [sys.executable, "-m", "needlebend.cli", "serve", "--gauge", "18", "--tip-load-n", "1.4", "--depth-axis", "0,1,0"]
_SRC = str(Path(__file__).resolve().parents[2] / "src")


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT-in-background"])
def test_serve_stops_cleanly_on_sigterm_and_background_sigint(truth, tmp_path, how):
    import os
    import signal
    import subprocess

    folder = tmp_path / "s"
    ignore_int = how.startswith("SIGINT")  # a shell's background job starts with SIGINT ignored
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in [_SRC, os.environ.get("PYTHONPATH", "")] if p))
    child = subprocess.Popen(
        _SERVE + ["--listen", "127.0.0.1:0", "--session", str(folder)], stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_int else None,
    )
    try:
        line = child.stderr.readline()
        port = int(line.split("listening on 127.0.0.1:")[1].split(";")[0])
        peer = raw_peer.Peer(port)
        frames = Frames(seed=27)
        for j in range(40, 46):
            peer.send(raw_peer.depth_transform(truth.depth[j]) +
                      raw_peer.image(frames(truth.tip_lateral[j]), image_matrix(truth.depth[j])))
            assert peer.receive("NeedlebendStatus") is not None
        child.send_signal(signal.SIGINT if ignore_int else signal.SIGTERM)
        _, err = child.communicate(timeout=20)
        peer.close()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(5)
    assert child.returncode == 0, err
    assert "frames 6 processed" in err  # the summary
    session = read_session(folder)
    assert len(session.frames) == 6 and len(session.images) == 6
    assert not [p for p in folder.rglob("*") if ".part" in p.name or p.stat().st_size == 0]
