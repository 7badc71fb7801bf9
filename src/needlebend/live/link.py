"""One OpenIGTLink socket endpoint (client or server) with its reader thread and back-off.

The sockets are this package's own, not pyigtl's ``OpenIGTLinkClient`` /
``Server``, because those keep one message per device and never notice a
peer that closed, reconnect in a tight loop without back-off, print
tracebacks on errors and install process-wide signal handlers.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from dataclasses import dataclass

from .wire import MalformedMessage, StreamReader

__all__ = ["STABLE_CONNECTION_S", "LinkSpec", "Link", "parse_host_port"]


def parse_host_port(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` as (host, port).

    Raises
    ------
    ValueError
        If the port is not an integer in [0, 65535].
    """
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or default_host
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"address must be HOST:PORT (got {text!r})") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port must be in [0, 65535] (got {p})")
    return host, p


@dataclass(frozen=True)
class LinkSpec:
    """One OpenIGTLink endpoint.

    Parameters
    ----------
    mode : {"client", "server"}
        Connect to ``host:port`` (PLUS is the server) or listen there.
    host : str
        Default 127.0.0.1 (loopback).
    port : int
        PLUS's default OpenIGTLink port is 18944; 0 lets a server pick one (a client needs a real port).
    backoff_initial_s, backoff_max_s : float
        Client reconnect delay: doubles from the first to the second.
    """

    mode: str = "client"
    host: str = "127.0.0.1"
    port: int = 18944
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 5.0

    def __post_init__(self):
        if self.mode not in ("client", "server"):
            raise ValueError(f"mode must be 'client' or 'server' (got {self.mode!r})")
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"port must be in [0, 65535] (got {self.port})")
        if self.mode == "client" and int(self.port) == 0:
            raise ValueError("port must be in [1, 65535] to connect to (got 0)")
        if not 0 < self.backoff_initial_s <= self.backoff_max_s:
            raise ValueError("backoff must satisfy 0 < backoff_initial_s <= backoff_max_s")


#: A connection that closes sooner than this after opening counts as failed: the back-off goes on, s.
STABLE_CONNECTION_S = 1.0


class Link:
    """A client or server OpenIGTLink link with its own reader thread.

    Parameters
    ----------
    spec : LinkSpec
    on_message : callable
        ``on_message(fields, body, t_received)`` for every complete message
        (``t_received`` from :func:`time.perf_counter`).
    on_event : callable, optional
        ``on_event(kind, text)`` on every change of state: "connected",
        "disconnected", "retrying" (the first failed attempt of a series),
        "refused" (a second peer turned away), "error".
    refusal : bytes, optional
        Server: sent to a second peer before it is closed, while one is served.

    Notes
    -----
    A client backs off after every failed connection attempt and after every
    connection that closed within :data:`STABLE_CONNECTION_S` (a peer that
    accepts and drops at once): the delay doubles from ``backoff_initial_s``
    to ``backoff_max_s`` and returns to the start only after a connection that
    lasted. A server serves one peer at a time; a second one is told so
    (``refusal``) and closed, never left waiting in the backlog.
    """

    def __init__(self, spec: LinkSpec, on_message, on_event=None, refusal: bytes | None = None):
        self.spec = spec
        self._on_message = on_message
        self._on_event = on_event or (lambda kind, text: None)
        self._refusal = refusal
        self._sock: socket.socket | None = None
        self._listener: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.connections = 0
        self.refused = 0
        self.reconnect_delays: list[float] = []
        self.port = spec.port
        if spec.mode == "server":
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((spec.host, spec.port))
            ls.listen(4)
            ls.settimeout(0.1)
            self._listener = ls
            self.port = ls.getsockname()[1]

    # ------------------------------------------------------------ control
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"igtl-{self.spec.mode}-{self.port}", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._close_peer()
        if self._thread is not None:
            self._thread.join(timeout)
        if self._listener is not None:
            self._listener.close()

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def wait_connected(self, timeout: float) -> bool:
        """True once a peer is connected, False after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._sock is not None:
                return True
            time.sleep(0.005)
        return False

    def send(self, data: bytes) -> bool:
        """Send whole messages; False (nothing sent) when no peer is connected or it fails."""
        sock = self._sock
        if sock is None:
            return False
        try:
            with self._send_lock:
                sock.sendall(data)
            return True
        except OSError as exc:
            self._on_event("error", f"send failed: {exc}")
            self._close_peer()
            return False

    # ------------------------------------------------------------ internals
    def _where(self) -> str:
        if self.spec.mode == "server":
            return f"server link on port {self.port}"
        return f"client link to {self.spec.host}:{self.spec.port}"

    def _close_peer(self, why: str = "") -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
            self._on_event("disconnected", self._where() + (f" ({why})" if why else ""))

    def _open(self) -> socket.socket | None:
        if self.spec.mode == "server":
            try:
                sock, addr = self._listener.accept()
            except (socket.timeout, OSError):
                return None
        else:
            sock = socket.create_connection((self.spec.host, self.spec.port), timeout=1.0)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(None)
        return sock

    def _back_off(self, delay: float) -> float:
        """Wait ``delay`` (recorded) and return the next one."""
        self.reconnect_delays.append(delay)
        self._stop.wait(delay)
        return min(2 * delay, self.spec.backoff_max_s)

    def _run(self) -> None:
        delay = self.spec.backoff_initial_s
        failing = False  # a series of failed attempts is reported once
        while not self._stop.is_set():
            try:
                sock = self._open()
            except OSError as exc:
                if not failing:
                    self._on_event("retrying", f"cannot connect to {self.spec.host}:{self.spec.port} ({exc}); "
                                               f"retrying with back-off up to {self.spec.backoff_max_s:g} s")
                    failing = True
                delay = self._back_off(delay)
                continue
            if sock is None:
                continue
            failing = False
            self._sock = sock
            self.connections += 1
            opened = time.monotonic()
            self._on_event("connected", self._where())
            why = self._read(sock)
            lasted = time.monotonic() - opened
            if self.spec.mode == "client" and lasted < STABLE_CONNECTION_S and not self._stop.is_set():
                why = f"{why}; closed after {lasted:.2f} s: backing off {delay:g} s"
                self._close_peer(why)
                delay = self._back_off(delay)
            else:
                self._close_peer(why)
                delay = self.spec.backoff_initial_s
                if self.spec.mode == "client" and not self._stop.is_set():
                    delay = self._back_off(delay)

    def _refuse(self) -> None:
        """Turn away a second peer while one is served."""
        try:
            extra, addr = self._listener.accept()
        except (socket.timeout, OSError):
            return
        try:
            extra.settimeout(1.0)
            if self._refusal:
                extra.sendall(self._refusal)
            extra.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        extra.close()
        self.refused += 1
        self._on_event("refused", f"a second client ({addr[0]}:{addr[1]}) on port {self.port} was refused: "
                                  "one client at a time")

    def _read(self, sock: socket.socket) -> str:
        """Read until the peer closes or the stream is out of step; returns why it ended."""
        reader = StreamReader()
        watch = [sock] if self._listener is None else [sock, self._listener]
        while not self._stop.is_set() and self._sock is sock:
            try:
                ready, _, _ = select.select(watch, [], [], 0.1)
                if self._listener is not None and self._listener in ready:
                    self._refuse()
                if sock not in ready:
                    continue
                data = sock.recv(1 << 20)
            except (OSError, ValueError) as exc:
                return f"read failed: {exc}"
            if not data:
                return "closed by the peer"
            reader.feed(data)
            try:
                for fields, body in reader.messages():
                    self._on_message(fields, body, time.perf_counter())
            except MalformedMessage as exc:
                self._on_event("error", f"{exc}; reconnecting")
                return "stream out of step"
        return "stopped"
