"""Live guidance over OpenIGTLink (:mod:`needlebend.live.service` explains the set-up).

wire (bytes and codecs) < link (one socket endpoint) < recording, replay;
config, inputs < guidance (the core, no threads) < service (links + threads).
"""

from .config import DeviceNames, LiveConfig
from .guidance import FrameResult, GuidanceCore
from .inputs import Inputs, parse_depth_text
from .link import Link, LinkSpec, parse_host_port
from .recording import Recorder, Session, read_session
from .replay import replay_session
from .service import LiveService
from .wire import (
    HEADER,
    MalformedMessage,
    NdArrayMessage,
    PolyData,
    StreamReader,
    decode_message,
    decode_polydata,
    encode_message,
    parse_header,
)

__all__ = [
    "DeviceNames",
    "FrameResult",
    "GuidanceCore",
    "HEADER",
    "Inputs",
    "Link",
    "LinkSpec",
    "LiveConfig",
    "LiveService",
    "MalformedMessage",
    "NdArrayMessage",
    "PolyData",
    "Recorder",
    "Session",
    "StreamReader",
    "decode_message",
    "decode_polydata",
    "encode_message",
    "parse_header",
    "parse_depth_text",
    "parse_host_port",
    "read_session",
    "replay_session",
]
