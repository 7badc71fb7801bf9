"""Commands ``serve`` and ``replay``: the live OpenIGTLink service (:mod:`needlebend.live.service`).

Lengths on the command line are mm (as the flag names say), converted to SI
here. Bad input exits with code 2 and one ``error: ...`` line.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
from datetime import datetime
from pathlib import Path

import click

from .common import build_needle, finite, in_range, n_links_type, needle_options, parse_numbers
from ..model.lumped import K1_RANGE, LumpedModel

__all__ = ["register"]


class _ConsoleHandler(logging.Handler):
    """The live service's log lines (connects, disconnects, link errors, skipped messages) on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            click.echo(f"needlebend serve: {record.getMessage()}", err=True)
        except Exception:  # a closed console must not stop the service
            self.handleError(record)


def _on_signals(stop: threading.Event) -> dict:
    """SIGTERM and SIGINT both stop ``serve`` cleanly (also when started in the background, where
    the shell ignores SIGINT); returns the previous handlers. Outside the main thread: nothing."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        previous[sig] = signal.signal(sig, lambda signum, frame: stop.set())
    return previous


def _restore_signals(previous: dict) -> None:
    for sig, h in previous.items():
        signal.signal(sig, h)


def _triple(name: str, text: str | None, n: int):
    return parse_numbers(name, text, (n,), layout=f"{n} comma-separated numbers")


def _address(name: str, text: str):
    from ..live import parse_host_port

    try:
        return parse_host_port(text)
    except ValueError as exc:
        raise click.UsageError(f"{name}: {exc}") from None


def _device_options(f):
    from ..live import DeviceNames

    d = DeviceNames()
    for flag, attr, what in reversed(
        [
            ("--image-device", "image", "incoming IMAGE"),
            ("--depth-transform-device", "depth_transform", "incoming TRANSFORM of the needle base"),
            ("--depth-device", "depth_value", "incoming STRING/NDARRAY depth, mm"),
            ("--force-device", "force", "incoming NDARRAY/STRING force/torque Fx Fy Fz Tx Ty Tz"),
            ("--tip-device", "tip_transform", "outgoing TRANSFORM of the predicted tip"),
            ("--point-device", "tip_point", "outgoing POINT of the predicted tip"),
            ("--path-device", "path", "outgoing POLYDATA of the predicted path"),
            ("--status-device", "status", "outgoing STRING status"),
            ("--bevel-device", "bevel", "incoming STRING flip/0/180 or TRANSFORM roll of the bevel"),
            ("--planned-path-device", "planned_path", "outgoing POLYDATA of the path with the planned flips"),
        ]
    ):
        f = click.option(flag, attr + "_name", default=getattr(d, attr), show_default=True, help=f"Device name: {what}.")(f)
    return f


def register(group: click.Group) -> None:
    """Add ``serve`` and ``replay`` to ``group``."""

    @group.command("serve")
    @needle_options
    @click.option("--n-links", type=n_links_type(), default=50, show_default=True, help="Links of the lumped model.")
    @click.option("--tip-load-n", type=float, required=True, help="Transverse tip load Q, N (thin-sample experiment).")
    @click.option("--k1", type=float, help="Known tissue exponent k1 (else fitted).")
    @click.option("--final-depth-mm", type=float, default=140.0, show_default=True, help="Predict the path to this depth.")
    @click.option("--connect", "connect", default=None, help="Connect to HOST:PORT (PLUS server) [default 127.0.0.1:18944].")
    @click.option("--listen", "listen", default=None, help="Listen on [HOST:]PORT instead of connecting.")
    @click.option("--publish-listen", default=None, help="Publish on a separate server [HOST:]PORT (Slicer connects there).")
    @_device_options
    @click.option("--depth-axis", default="0,0,1", show_default=True, help="Insertion direction in the depth TRANSFORM's frame.")
    @click.option("--depth-origin-mm", default="0,0,0", show_default=True, help="Needle-base translation with the tip at the surface, mm.")
    @click.option("--axis-px", default=None, help="Unbent needle position in the image, COLUMN,ROW px [default: first frame].")
    @click.option("--bend-axis", type=click.Choice(["x", "y"]), default="x", show_default=True, help="Image axis of the deflection.")
    @click.option("--bend-sign", type=click.Choice(["1", "-1"]), default="1", show_default=True,
                  help="1: deflection along +--bend-axis in the image; -1: against it.")
    @click.option("--probe", type=click.Choice(["follow", "fixed"]), default="follow", show_default=True,
                  help="The probe follows the tip, or is held at a fixed plane (--probe-depth-mm).")
    @click.option("--probe-depth-mm", type=float, default=None,
                  help="Fixed probe: depth of its plane below the tissue surface, mm (required with --probe fixed).")
    @click.option("--fixed-model", type=click.Choice(["path-memory", "lumped"]), default="path-memory", show_default=True,
                  help="Fixed probe: the model fitted to the shaft offsets (docs/live.md).")
    @click.option("--target-depth-mm", type=float, default=None,
                  help="Plan bevel flips to a target at this depth, mm: flips in the status, the planned path published.")
    @click.option("--target-offset-mm", type=float, default=0.0, show_default=True,
                  help="Lateral offset wanted at the target depth, mm (0: on the axis).")
    @click.option("--flip-spacing-mm", type=float, default=10.0, show_default=True, help="Least distance between flips, mm.")
    @click.option("--session", "session", default=None, help="New session folder to record to [default: needlebend-session-DATE].")
    @click.option("--no-record", is_flag=True, help="Record nothing.")
    @click.option("--no-images", is_flag=True, help="Record the messages but not the frames.")
    @click.option("--duration-s", type=float, default=None, help="Stop after this many seconds [default: until Ctrl-C].")
    @click.option("--deflection-sd-mm", type=float, default=None,
                  help="SD of a tracked deflection, mm: the status then carries the 95 % interval of the final tip.")
    def serve(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material, n_links, tip_load_n, k1, final_depth_mm,
              connect, listen, publish_listen, depth_axis, depth_origin_mm, axis_px, bend_axis, bend_sign, probe,
              probe_depth_mm, fixed_model, target_depth_mm, target_offset_mm, flip_spacing_mm, session,
              no_record, no_images, duration_s, deflection_sd_mm, **names):
        """Live guidance: track, identify and publish the predicted tip over OpenIGTLink."""
        from ..live import DeviceNames, LinkSpec, LiveConfig, LiveService

        needle = build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material)
        q = finite("--tip-load-n", tip_load_n)
        if q == 0:
            raise click.UsageError("--tip-load-n must be non-zero (got 0)")
        try:
            LumpedModel(needle, n_links).check_tip_load(q)
        except ValueError as exc:
            raise click.UsageError("--tip-load-n: " + str(exc).splitlines()[0].replace("tip_load ", "", 1)) from None
        in_range("--k1", k1, *K1_RANGE, "", closed_low=True)
        in_range("--final-depth-mm", final_depth_mm, 0.0, length_mm, "mm")
        in_range("--target-depth-mm", target_depth_mm, 0.0, length_mm, "mm")
        in_range("--target-offset-mm", target_offset_mm, -length_mm, length_mm, "mm", closed_low=True)
        in_range("--flip-spacing-mm", flip_spacing_mm, 0.0, length_mm, "mm", closed_low=True)
        finite("--duration-s", duration_s, positive=True)
        in_range("--deflection-sd-mm", deflection_sd_mm, 0.0, 10.0, "mm")
        if probe == "fixed":
            if probe_depth_mm is None:
                raise click.UsageError("--probe-depth-mm is required with --probe fixed")
            if not (math.isfinite(probe_depth_mm) and 0 < probe_depth_mm < needle.length * 1e3):
                raise click.UsageError(f"--probe-depth-mm must be in (0, {needle.length * 1e3:g}) mm (got {probe_depth_mm!r})")
            if axis_px is None:
                raise click.UsageError("--axis-px is required with --probe fixed: the needle is already bent when it "
                                       "reaches the plane")
        elif probe_depth_mm is not None:
            raise click.UsageError("--probe-depth-mm needs --probe fixed")
        if connect is not None and listen is not None:
            raise click.UsageError("--connect and --listen must not be given together (got both)")
        if listen is not None:
            host, port = _address("--listen", listen)
            source = LinkSpec("server", host, port)
        else:
            host, port = _address("--connect", "127.0.0.1:18944" if connect is None else connect)
            if port == 0:
                raise click.UsageError("--connect: port must be in [1, 65535] to connect to (got 0)")
            source = LinkSpec("client", host, port)
        sink = None
        if publish_listen is not None:
            h, p = _address("--publish-listen", publish_listen)
            sink = LinkSpec("server", h, p)
        try:
            devices = DeviceNames(**{k[: -len("_name")]: v for k, v in names.items()})
            cfg = LiveConfig(
                LumpedModel(needle, n_links), q, k1=k1, final_depth=final_depth_mm * 1e-3,
                needle_radius=needle.outer_radius, devices=devices, axis_px=_triple("--axis-px", axis_px, 2),
                bend_axis=bend_axis, bend_sign=int(bend_sign), depth_axis=_triple("--depth-axis", depth_axis, 3),
                depth_origin_mm=_triple("--depth-origin-mm", depth_origin_mm, 3), probe=probe,
                probe_depth=probe_depth_mm * 1e-3 if probe == "fixed" else None, fixed_model=fixed_model,
                target_depth=None if target_depth_mm is None else target_depth_mm * 1e-3,
                target_offset=target_offset_mm * 1e-3, flip_spacing=flip_spacing_mm * 1e-3,
                deflection_sd=None if deflection_sd_mm is None else deflection_sd_mm * 1e-3,
            )
        except ValueError as exc:
            raise click.UsageError(str(exc).splitlines()[0]) from None
        folder = None
        if not no_record:
            folder = Path(session) if session else Path(f"needlebend-session-{datetime.now():%Y%m%d-%H%M%S}")
            if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
                raise click.UsageError(f"--session {str(folder)!r} exists and is not empty; choose a new folder")
        try:
            svc = LiveService(cfg, source, sink, session=folder, record_images=not no_images)
        except OSError as exc:
            raise click.UsageError(f"cannot open the link ({exc.strerror or exc})") from None
        stop = threading.Event()
        handler = _ConsoleHandler()
        logger = logging.getLogger("needlebend.live")
        logger.addHandler(handler)
        level = logger.level
        logger.setLevel(logging.INFO)
        previous = _on_signals(stop)
        try:
            svc.start()
            where = (f"listening on {source.host}:{svc.source.port}" if source.mode == "server"
                     else f"connecting to {host}:{port}")
            click.echo(f"needlebend serve: {where}; recording to {folder if folder else 'nothing'}; "
                       "Ctrl-C (or SIGTERM) stops", err=True)
            stop.wait(duration_s)
        except KeyboardInterrupt:
            pass
        finally:
            svc.stop()
            _restore_signals(previous)
            logger.removeHandler(handler)
            logger.setLevel(level)
        s = svc.stats
        click.echo(
            f"frames {s['frames_processed']} processed, {s['frames_dropped']} dropped, {s['frames_held']} held; "
            f"{s['malformed'] + s['unknown']} messages skipped; {s['published']} published; "
            f"{s['refused']} clients refused", err=True
        )
        rec = svc.recorder
        if rec is not None:
            click.echo(f"recorded to {folder}: {rec.images} images ({rec.images_not_recorded} frames without their "
                       f"pixels: recorder behind), {rec.lost} rows lost", err=True)

    @group.command("replay")
    @click.argument("session", type=click.Path(file_okay=False))
    @click.option("--to", "to", required=True, help="Send to HOST:PORT (the service or Slicer, listening).")
    @click.option("--fast", is_flag=True, help="As fast as possible instead of the recorded pace.")
    @click.option("--timeout-s", type=float, default=10.0, show_default=True, help="Wait this long for the connection.")
    def replay(session, to, fast, timeout_s):
        """Send a recorded session's received messages to HOST:PORT again."""
        from ..live import LinkSpec, replay_session

        host, port = _address("--to", to)
        finite("--timeout-s", timeout_s, positive=True)
        if not (Path(session) / "messages.csv").exists():
            raise click.UsageError(f"SESSION {session!r} is not a needlebend session (no messages.csv)")
        try:
            n = replay_session(session, LinkSpec("client", host, port, 0.05, 1.0), fast=fast, connect_timeout=timeout_s)
        except ValueError as exc:
            raise click.UsageError(str(exc).splitlines()[0]) from None
        click.echo(f"replayed {n} messages to {host}:{port}", err=True)
