"""Commands ``serve`` and ``replay``: the live OpenIGTLink service (:mod:`needlebend.live.service`).

Lengths on the command line are mm (as the flag names say), converted to SI
here. Bad input exits with code 2 and one ``error: ...`` line.
"""

from __future__ import annotations

import logging
import signal
import threading
from datetime import datetime
from pathlib import Path

import click

from .._checks import LengthError, check_output_folder
from ..model.lumped import K1_RANGE, LumpedModel
from .common import Number, build_needle, library, n_links_type, needle_options, parse_numbers, reword

__all__ = ["register", "serve", "replay"]

#: :class:`~needlebend.live.LiveConfig`'s parameter names as the flags of ``serve``.
FLAGS = {
    "tip_load": "--tip-load-n", "k1": "--k1", "final_depth": "--final-depth-mm", "probe_depth": "--probe-depth-mm",
    "axis_px": "--axis-px", "probe='fixed'": "--probe fixed", "probe='follow'": "--probe follow",
    "target_depth": "--target-depth-mm", "target_offset": "--target-offset-mm", "flip_spacing": "--flip-spacing-mm",
    "deflection_sd": "--deflection-sd-mm", "fixed_model": "--fixed-model",
}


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


def _link(name: str, mode: str, text: str, *backoff: float):
    """The :class:`~needlebend.live.LinkSpec` of ``--connect``/``--listen``/``--to`` ``text``; its errors name the flag."""
    from ..live import LinkSpec, parse_host_port

    try:
        return LinkSpec(mode, *parse_host_port(text), *backoff)
    except ValueError as exc:
        raise click.UsageError(f"{name}: {exc}") from None


#: (flag, DeviceNames field, help) of every device-name option.
_DEVICE_FLAGS = (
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
)


def _device_options(f):
    from ..live import DeviceNames

    d = DeviceNames()
    for flag, attr, what in reversed(_DEVICE_FLAGS):
        f = click.option(flag, attr + "_name", default=getattr(d, attr), show_default=True, help=f"Device name: {what}.")(f)
    return f


def _devices(names):
    """The :class:`~needlebend.live.DeviceNames` of the ``--*-device`` options; an error names the flag."""
    from ..live import DeviceNames

    try:
        return DeviceNames(**{k[: -len("_name")]: v for k, v in names.items()})
    except ValueError as exc:
        field, _, rest = str(exc).partition(": ")
        flag = {attr: flag for flag, attr, _ in _DEVICE_FLAGS}.get(field, field)
        raise click.UsageError(f"{flag}: {rest}") from None


def _config(needle, n_links, tip_load_n, k1, final_depth_mm, depth_axis, depth_origin_mm, axis_px, bend_axis,
            bend_sign, probe, probe_depth_mm, fixed_model, target_depth_mm, target_offset_mm, flip_spacing_mm,
            deflection_sd_mm, names):
    """The :class:`~needlebend.live.LiveConfig` (SI) of the options; its rules' errors said with the flags, in mm."""
    from ..live import LiveConfig

    mm = lambda v: None if v is None else v * 1e-3  # noqa: E731
    model = library(lambda: LumpedModel(needle, n_links), {"n_links": "--n-links"})
    devices = _devices(names)
    si = dict(
        k1=k1, final_depth=mm(final_depth_mm), needle_radius=needle.outer_radius, devices=devices,
        axis_px=_triple("--axis-px", axis_px, 2), bend_axis=bend_axis, bend_sign=int(bend_sign),
        depth_axis=_triple("--depth-axis", depth_axis, 3), depth_origin_mm=_triple("--depth-origin-mm", depth_origin_mm, 3),
        probe=probe, probe_depth=mm(probe_depth_mm), fixed_model=fixed_model, target_depth=mm(target_depth_mm),
        target_offset=mm(target_offset_mm), flip_spacing=mm(flip_spacing_mm), deflection_sd=mm(deflection_sd_mm),
    )
    try:
        return LiveConfig(model, tip_load_n, **si)
    except LengthError as exc:
        raise click.UsageError(reword(exc.say(1e3, "mm"), FLAGS)) from None
    except ValueError as exc:
        raise click.UsageError(reword(str(exc).splitlines()[0], FLAGS)) from None


def _links(connect, listen, publish_listen):
    """The source and (with ``--publish-listen``) the sink link."""
    if connect is not None and listen is not None:
        raise click.UsageError("--connect and --listen must not be given together (got both)")
    if listen is not None:
        source = _link("--listen", "server", listen)
    else:
        source = _link("--connect", "client", "127.0.0.1:18944" if connect is None else connect)
    sink = None if publish_listen is None else _link("--publish-listen", "server", publish_listen)
    return source, sink


def _session_folder(session, no_record) -> Path | None:
    """The new (or empty) session folder, None with ``--no-record``; the rule is :func:`check_output_folder`."""
    if no_record:
        return None
    folder = Path(session) if session else Path(f"needlebend-session-{datetime.now():%Y%m%d-%H%M%S}")
    try:
        return check_output_folder("--session", folder, create=False)
    except (FileExistsError, ValueError) as exc:
        raise click.UsageError(str(exc).replace("pass force=True to write into it", "choose a new folder")) from None


def _run(svc, source, folder, duration_s) -> None:
    """Start ``svc``, log to the console, and stop on Ctrl-C, SIGTERM or after ``duration_s``."""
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
                 else f"connecting to {source.host}:{source.port}")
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


def _summary(svc, folder) -> None:
    """The service's counts, and what was recorded, on stderr."""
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


_MM = Number(unit="mm")


@click.command("serve")
@needle_options
@click.option("--n-links", type=n_links_type(), default=50, show_default=True, help="Links of the lumped model.")
@click.option("--tip-load-n", type=Number(unit="N"), required=True, help="Transverse tip load Q, N (thin-sample experiment).")
@click.option("--k1", type=Number(*K1_RANGE, closed_low=True), help="Known tissue exponent k1 (else fitted).")
@click.option("--final-depth-mm", type=_MM, default=140.0, show_default=True, help="Predict the path to this depth.")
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
@click.option("--probe-depth-mm", type=_MM, default=None,
              help="Fixed probe: depth of its plane below the tissue surface, mm (required with --probe fixed).")
@click.option("--fixed-model", type=click.Choice(["path-memory", "lumped"]), default="path-memory", show_default=True,
              help="Fixed probe: the model fitted to the shaft offsets (docs/live.md).")
@click.option("--target-depth-mm", type=_MM, default=None,
              help="Plan bevel flips to a target at this depth, mm: flips in the status, the planned path published.")
@click.option("--target-offset-mm", type=_MM, default=0.0, show_default=True,
              help="Lateral offset wanted at the target depth, mm (0: on the axis).")
@click.option("--flip-spacing-mm", type=_MM, default=10.0, show_default=True, help="Least distance between flips, mm.")
@click.option("--session", "session", default=None, help="New session folder to record to [default: needlebend-session-DATE].")
@click.option("--no-record", is_flag=True, help="Record nothing.")
@click.option("--no-images", is_flag=True, help="Record the messages but not the frames.")
@click.option("--duration-s", type=Number(positive=True), default=None, help="Stop after this many seconds [default: until Ctrl-C].")
@click.option("--deflection-sd-mm", type=_MM, default=None,
              help="SD of a tracked deflection, mm: the status then carries the 95 % interval of the final tip.")
def serve(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material, n_links, connect, listen, publish_listen,
          session, no_record, no_images, duration_s, **options):
    """Live guidance: track, identify and publish the predicted tip over OpenIGTLink."""
    from ..live import LiveService

    names = {k: options.pop(k) for k in list(options) if k.endswith("_name")}
    needle = build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material)
    cfg = _config(needle, n_links, names=names, **options)
    source, sink = _links(connect, listen, publish_listen)
    folder = _session_folder(session, no_record)
    try:
        svc = LiveService(cfg, source, sink, session=folder, record_images=not no_images)
    except OSError as exc:
        raise click.UsageError(f"cannot open the link ({exc.strerror or exc})") from None
    _run(svc, source, folder, duration_s)
    _summary(svc, folder)


@click.command("replay")
@click.argument("session", type=click.Path(file_okay=False))
@click.option("--to", "to", required=True, help="Send to HOST:PORT (the service or Slicer, listening).")
@click.option("--fast", is_flag=True, help="As fast as possible instead of the recorded pace.")
@click.option("--timeout-s", type=Number(positive=True), default=10.0, show_default=True,
              help="Wait this long for the connection.")
def replay(session, to, fast, timeout_s):
    """Send a recorded session's received messages to HOST:PORT again."""
    from ..live import replay_session

    link = _link("--to", "client", to, 0.05, 1.0)
    if not (Path(session) / "messages.csv").exists():
        raise click.UsageError(f"SESSION {session!r} is not a needlebend session (no messages.csv)")
    n = library(lambda: replay_session(session, link, fast=fast, connect_timeout=timeout_s))
    click.echo(f"replayed {n} messages to {link.host}:{link.port}", err=True)


def register(group: click.Group) -> None:
    """Add ``serve`` and ``replay`` to ``group``."""
    group.add_command(serve)
    group.add_command(replay)
