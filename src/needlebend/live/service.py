r"""Live guidance over OpenIGTLink: track, identify and predict while the needle goes in.

:class:`LiveService` joins a PLUS / 3D Slicer set-up. It receives transverse
ultrasound frames (IMAGE), the insertion depth (a TRANSFORM of the needle
base, or a STRING / NDARRAY from an insertion robot) and, optionally, base
force/torque samples (NDARRAY or STRING); for every frame it tracks the
needle's cross-section (:mod:`needlebend.imaging.transverse`), adds the tip
deflection to the observations, refits the tissue parameters
(:func:`needlebend.model.identification.identify`) and publishes

=====================  ==========  ====================================================
device (default)       type        content
=====================  ==========  ====================================================
``PredTipToReference``  TRANSFORM   translation = predicted tip, RAS mm; rotation identity
``PredictedTip``       POINT       the same point (Slicer shows it as a fiducial)
``PredictedPath``      POLYDATA    the predicted tip path from depth 0 to the final
                                   depth: points (RAS mm) and one polyline
``NeedlebendStatus``   STRING      what the estimate rests on (``key=value`` pairs)
``VirtualSensorTip``   STRING      the virtual-sensor tip deflection (with force input)
=====================  ==========  ====================================================

Units
-----
SI inside (m, N, N·m, s). On the wire, positions are RAS millimetres because
that is what Slicer and PLUS use: the IMAGE's IJK-to-RAS matrix, TRANSFORM
translations and the published points are mm. A depth STRING or NDARRAY is
read as mm too (what insertion robots report); a value followed by ``m``
(``"0.052 m"``) is taken as metres.

Geometry
--------
By default (``probe="follow"``) the probe follows the tip (the image plane
contains the tip, as in :mod:`needlebend.experiments.simulate`' ``us_image``) and each
frame is an observation of the tip deflection at the current depth. With
``probe="fixed"`` the probe is held at the plane ``probe_depth`` below the
surface (as ``probe_image``): frames before the tip reaches the plane are
ignored (status ``waiting=1``); the crossing frame is a tip observation at
depth ``probe_depth`` and gives the first identification
(:func:`~needlebend.model.identification.identify`: root on k0 with k1 given, else
the paper's pattern search); later frames show the shaft's offset at the
plane while the tip goes deeper and refine the fit
(:func:`~needlebend.model.identification.identify_fixed_plane`). The unbent axis
must then be given (``axis_px``): the needle is already bent when it first
appears. The tracked centre ``(x, y)``
in pixels is mapped to RAS by the IMAGE's matrix ``M``. The unbent axis is
``axis_px`` (given, or the first confidently tracked position: start the
service before the tip bends). The deflection is the offset along the image
column direction (``bend_axis="x"``, the default) or the row direction,
times ``bend_sign`` (+1: the tip load points to +x). Depths other than the
image plane's (the current depth d when following, ``probe_depth`` when
fixed) are placed along the image normal ``n = M[:3, 2]`` (unit), times
``insertion_sign``: ``P(d') = M (axis + v(d')/s, ...) + (d' - d_plane) n``.

Wire handling
-------------
The package is cut along its jobs: :mod:`~needlebend.live.wire` (bytes,
codecs, the stream parser), :mod:`~needlebend.live.link` (one socket
endpoint), :mod:`~needlebend.live.recording`, :mod:`~needlebend.live.replay`,
:mod:`~needlebend.live.guidance` (the core: frame in, estimate and messages
out, no threads) and this module, which joins them with threads. Here:

* every message's CRC-64 is checked; a bad CRC, an unknown type or a body
  that does not unpack is logged and skipped (the stream stays in step
  because the header gives the body size); an undecodable header or a body
  larger than ``max_body_bytes`` cannot be skipped safely, so the link is
  dropped and reopened;
* a client reconnects with exponential back-off (``backoff_initial_s``
  doubling up to ``backoff_max_s``); a server accepts the next peer;
* frames wait in a queue of ``queue_frames`` (default 2); when a newer one
  arrives the oldest is dropped and counted (``frames_dropped``): never a
  queue without bound;
* a bad frame (undecodable, or no needle found) does not change the
  estimate: the last prediction is published again with ``held=1`` and the
  reason in the status.

Recording
---------
A session folder (:class:`Recorder`) receives, written by its own thread and
flushed after every entry: ``messages.csv`` (every received and published
message: wall time, direction, type, device, IGTL timestamp, payload as
text), ``images/NNNNNN.mha`` (each received frame as a one-frame PLUS
sequence metafile with its ``ImageToReference`` transform, written to a
temporary name and renamed, so a killed process leaves only whole files) and
``frames.csv`` (per processed frame: depth, tracked deflection, confidence,
prediction, latency). :func:`~needlebend.live.recording.read_session` reads it back, also after a kill.

Prediction timing
-----------------
The prediction published for a frame uses the identification available when
the frame arrives; the frame's own observation enters the refit that runs
right after the publication (at most once per ``refit_step`` of depth), so a
refit never delays the frame that triggered it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import pyigtl

from .config import DeviceNames, LiveConfig
from .guidance import FrameResult, GuidanceCore
from .inputs import Inputs
from .link import Link, LinkSpec
from .recording import Recorder
from .wire import MalformedMessage, decode_message, payload_text, ras_matrix

__all__ = ["DeviceNames", "LiveConfig", "LiveService"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Pending:
    """A received frame waiting for the processing thread (``msg`` None: it could not be decoded)."""

    msg: object
    device: str
    timestamp: float
    t_received: float
    stamp: tuple
    reason: str = ""


class LiveService:
    """The live guidance service (module docstring).

    Parameters
    ----------
    config : LiveConfig
    source : LinkSpec
        Where the images, depths and forces come from (and where the
        predictions go when ``sink`` is None).
    sink : LinkSpec, optional
        A second link for the predictions (e.g. a server Slicer connects to).
    session : path, optional
        Session folder to record to (new or empty); None records nothing.
    record_images : bool
        Record the received frames too.
    max_pending_images : int
        Frames the recorder may be behind before it records a frame's row
        without its pixels (:class:`~needlebend.live.recording.Recorder`).

    Notes
    -----
    All state is in the instance; several services can run in one process.
    """

    def __init__(self, config: LiveConfig, source: LinkSpec, sink: LinkSpec | None = None, session=None,
                 record_images: bool = True, max_pending_images: int = 64):
        self.config = config
        self.recorder = Recorder(session, record_images, max_pending_images) if session is not None else None
        self.core = GuidanceCore(config)
        self.inputs = Inputs(config)
        self._frames: deque = deque()
        self._frames_cv = threading.Condition()
        self._stop = threading.Event()
        self._stats = {
            "received": 0, "frames_received": 0, "frames_dropped": 0, "malformed": 0, "unknown": 0,
            "published": 0, "publish_failed": 0, "connections": 0, "disconnects": 0, "refused": 0, "ignored_sink": 0,
        }
        self._reset = False
        self.latencies: deque = deque(maxlen=100_000)
        self.events: deque = deque(maxlen=1000)
        refusal = pyigtl.StringMessage(
            "held=1; refused=1; reason=another client is being served by this needlebend service: try again later",
            device_name=config.devices.status).pack()
        self.source = Link(source, self._on_message, self._on_source_event, refusal=refusal)
        self.sink = Link(sink, self._on_sink_message, self._on_event) if sink is not None else None
        self._worker = threading.Thread(target=self._process_loop, name="needlebend-live", daemon=True)

    # ------------------------------------------------------------ control
    def start(self) -> LiveService:
        """Start the links and the processing thread; returns self."""
        self._worker.start()
        self.source.start()
        if self.sink is not None:
            self.sink.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the links, finish the frame in progress and close the recording."""
        self._stop.set()
        with self._frames_cv:
            self._frames_cv.notify_all()
        self.source.stop()
        if self.sink is not None:
            self.sink.stop()
        self._worker.join(timeout)
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def stats(self) -> dict:
        """Counters of the links, the frames and the fit (a snapshot)."""
        s = dict(self._stats)
        s.update(self.core.stats)
        s["ignored"] = self.inputs.ignored + s.pop("ignored_sink")
        return s

    @property
    def observations(self) -> list[tuple[float, float]]:
        """The binned (depth, deflection) observations used by the fit, m (:class:`GuidanceCore`)."""
        return self.core.observations

    @property
    def identification(self):
        """The latest identification, or None."""
        return self.core.identification

    # ------------------------------------------------------------ receiving
    def _on_event(self, kind: str, text: str) -> None:
        """A link event: counted, logged (the console shows it) and recorded."""
        self.events.append((time.time(), kind, text))
        if kind == "connected":
            self._stats["connections"] += 1
        elif kind == "disconnected":
            self._stats["disconnects"] += 1
        elif kind == "refused":
            self._stats["refused"] += 1
        (log.warning if kind in ("error", "refused", "retrying") else log.info)("%s: %s", kind, text)
        if self.recorder is not None:
            self.recorder.message("event", kind.upper(), "", time.time(), text)

    def _on_source_event(self, kind: str, text: str) -> None:
        if kind == "connected":
            self._new_peer()
        self._on_event(kind, text)

    def _new_peer(self) -> None:
        """A peer connected on the source link (called before its first message is read).

        As a server each client is a new session: its frames get a new
        estimate, never the previous client's fit. As a client (PLUS restarted,
        a cable pulled) the estimate goes on, and the log says so.
        """
        if self._stats["connections"] == 0:
            return
        with self._frames_cv:
            stale, self._frames = list(self._frames), deque()
        for f in stale:
            self._dropped(f, "frame of the previous connection dropped")
        n = len(self.core.observations)
        if self.source.spec.mode == "server":
            self.inputs = Inputs(self.config)
            self._reset = True
            log.warning("new client: a new estimate starts (the previous client's %d observations%s are not used)",
                        n, " and fit" if self.core.identification is not None else "")
        elif n:
            log.warning("reconnected: the estimate so far (%d observations) goes on", n)

    def _on_sink_message(self, fields, body, t):  # Slicer may send back; record, use nothing
        self._stats["ignored_sink"] += 1

    def _malformed(self, why: str, unknown: bool = False) -> None:
        self._stats["unknown" if unknown else "malformed"] += 1
        log.warning("skipped: %s", why)
        if self.recorder is not None:
            self.recorder.message("in", "SKIPPED", "", time.time(), why)

    def _on_message(self, fields: dict, body: bytes, t_received: float) -> None:
        self._stats["received"] += 1
        dev, mtype, ts = fields["device_name"], fields["message_type"], fields["timestamp"]
        is_frame = mtype == "IMAGE" and dev == self.config.devices.image
        try:
            msg = decode_message(fields, body)
        except MalformedMessage as exc:
            self._malformed(str(exc), unknown=str(exc).startswith("unknown message type"))
            if is_frame:  # answered all the same: the estimate held, with the reason
                self._queue_frame(_Pending(None, dev, ts, t_received, (False, ""), f"undecodable image: {exc}"))
            return
        rec = self.recorder
        if is_frame:
            if rec is not None:
                rec.image(dev, ts, msg.image.reshape(msg.image.shape[-2:]), ras_matrix(msg))
            self._queue_frame(_Pending(msg, dev, ts, t_received, self.inputs.frame_stamp(ts)))
            return
        try:
            payload = self.inputs.apply(msg, mtype, dev, ts, t_received)
        except (ValueError, IndexError, TypeError) as exc:
            self._malformed(f"{mtype} {dev!r}: {exc}")
            return
        if rec is not None:
            rec.message("in", mtype, dev, ts, payload)

    def _queue_frame(self, pending: _Pending) -> None:
        self._stats["frames_received"] += 1
        stale = []
        with self._frames_cv:
            self._frames.append(pending)
            while len(self._frames) > self.config.queue_frames:
                stale.append(self._frames.popleft())
            self._frames_cv.notify()
        for f in stale:
            self._dropped(f, "stale frame dropped")

    def _dropped(self, f: _Pending, why: str) -> None:
        """Count a frame that will not be processed, with its ``drop`` row."""
        self._stats["frames_dropped"] += 1
        if self.recorder is not None:
            self.recorder.message("drop", "IMAGE", f.device, f.timestamp, why)

    # ------------------------------------------------------------ processing
    def _process_loop(self) -> None:
        while not self._stop.is_set():
            with self._frames_cv:
                while not self._frames and not self._stop.is_set():
                    self._frames_cv.wait(0.1)
                if self._stop.is_set():
                    return
                pending = self._frames.pop()  # newest
                stale, self._frames = list(self._frames), deque()  # anything older is stale
            for f in stale:
                self._dropped(f, "stale frame dropped")
            try:
                self._process(pending)
            except Exception as exc:  # the service must outlive any one frame
                log.exception("frame failed")
                self._on_event("error", f"frame failed: {type(exc).__name__}: {exc}")

    def _process(self, f: _Pending) -> None:
        if self._reset:
            self._reset = False
            self.core.reset()
        wall = time.time()
        extra = {"dropped": self._stats["frames_dropped"]}
        if f.msg is None:
            result = self.core.held_frame(f.timestamp, f.reason, extra_status=extra)
        else:
            depth = self.inputs.depth_at(f.timestamp, f.t_received, f.stamp)
            extra["pairing"] = self.inputs.rule or "none"
            result = self.core.process_frame(f.msg.image, ras_matrix(f.msg), depth, f.timestamp,
                                             force=self.inputs.force, extra_status=extra,
                                             bevel=self.inputs.bevel.snapshot())
        self._publish(result)
        latency = time.perf_counter() - f.t_received
        self.latencies.append(latency)
        self.core.learn(result)
        if self.recorder is not None:
            row = self.core.frame_row(result, latency)
            row["wall_time_s"] = f"{wall:.6f}"
            self.recorder.frame(row)

    # ------------------------------------------------------------ publishing
    def _publish(self, result: FrameResult) -> None:
        msgs = result.messages
        data = b"".join(m.pack() for m in msgs)
        link = self.sink if self.sink is not None else self.source
        if link.send(data):
            self._stats["published"] += len(msgs)
        else:
            self._stats["publish_failed"] += len(msgs)
        if self.recorder is not None:
            for m in msgs:
                self.recorder.message("out", m.message_type, m.device_name, result.timestamp, payload_text(m))
