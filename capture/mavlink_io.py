"""pymavlink, set up once for wirescan: MAVLink 2, connections by URI.

Import ``mavutil`` and ``mavlink`` from here, never from pymavlink directly:
pymavlink picks its wire protocol from an environment variable at import
time, and wirescan always speaks MAVLink 2 (needed for signing and for the
camera protocol's extension fields).
"""

from __future__ import annotations

import os
import threading

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .errors import WirescanError

__all__ = ["LinkError", "MavlinkWorker", "connect", "encode", "fields", "mavlink", "mavutil"]

URI_FORMS = ("udpin:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "tcpin:HOST:PORT",
             "/dev/ttyACM0,57600")


class LinkError(WirescanError):
    """A MAVLink connection that cannot be opened (bad URI, port in use, no device)."""


def connect(uri: str, *, source_system: int, source_component: int) -> mavutil.mavfile:
    """Open a MAVLink connection the way the MAVLink world writes them.

    ``udpin:0.0.0.0:14550``, ``udpout:127.0.0.1:14550``, ``tcp:HOST:PORT``,
    ``tcpin:HOST:PORT`` or a serial device with an optional baud rate
    (``/dev/ttyACM0,57600``).
    """
    baud = 57600
    device = uri
    if uri.startswith(("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")):
        _check_address(uri)
    else:
        if "," in uri:
            device, rate = uri.rsplit(",", 1)
            try:
                baud = int(rate)
            except ValueError:
                raise LinkError(f"{uri}: baud rate {rate!r} is not a number") from None
        if not os.path.exists(device):
            raise LinkError(f"{uri}: no such serial device (URIs look like "
                            f"{', '.join(URI_FORMS)})")
    try:
        return mavutil.mavlink_connection(device, baud=baud, source_system=source_system,
                                          source_component=source_component,
                                          dialect="ardupilotmega", autoreconnect=True)
    except OSError as exc:
        raise LinkError(f"{uri}: cannot open MAVLink connection: {exc.strerror or exc}") from None
    except Exception as exc:  # pymavlink raises bare Exceptions on malformed URIs
        raise LinkError(f"{uri}: cannot open MAVLink connection: {exc}") from None


def _check_address(uri: str) -> None:
    """HOST:PORT of a network URI: a port number and a host that resolves (pymavlink
    itself takes an unknown host without a word and then sends nowhere)."""
    import socket

    _, _, address = uri.partition(":")
    host, sep, port = address.rpartition(":")
    if not sep or not host:
        raise LinkError(f"{uri}: expected HOST:PORT after the scheme (URIs look like "
                        f"{', '.join(URI_FORMS)})")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise LinkError(f"{uri}: port {port!r} is not a number from 1 to 65535")
    try:
        socket.getaddrinfo(host, int(port))
    except (socket.gaierror, UnicodeError) as exc:
        raise LinkError(f"{uri}: host {host!r} not found ({exc})") from None


def fields(msg: object) -> dict:
    """A received message's fields by their MAVLink names."""
    data = msg.to_dict()  # type: ignore[attr-defined]
    data.pop("mavpackettype", None)
    return data


def encode(mav: object, name: str, values: dict) -> object:
    """Build message ``name`` (e.g. ``"ATTITUDE"``) from a field dict."""
    return getattr(mav, name.lower() + "_encode")(**values)


class MavlinkWorker:
    """A MAVLink endpoint served by one background thread: ``_run`` loops until stopped.

    Subclasses open ``self.conn`` and then call :meth:`_start_thread`; :meth:`stop` ends the
    thread and closes the connection (both the vehicle link and the emulated autopilot).
    """

    conn: mavutil.mavfile

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        raise NotImplementedError

    def _start_thread(self, name: str) -> None:
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        conn = getattr(self, "conn", None)
        if conn is not None:
            conn.close()
