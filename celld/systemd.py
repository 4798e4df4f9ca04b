"""systemd service notifications (``sd_notify``) over ``$NOTIFY_SOCKET``.

Written by hand: the protocol is one datagram per message on a unix socket
(``READY=1``, ``WATCHDOG=1``, ``STOPPING=1``, ``STATUS=...``), and the small libraries
that wrap it are unmaintained or pull in libsystemd. An abstract socket name starts
with ``@``. Without ``$NOTIFY_SOCKET`` (not run by systemd) every call is a no-op.

The watchdog period comes from ``$WATCHDOG_USEC`` (set by systemd from ``WatchdogSec``);
the daemon pings at half of it from its event loop, so a stuck loop is restarted.
"""

from __future__ import annotations

import os
import socket

__all__ = ["Notifier", "watchdog_period_s"]


class Notifier:
    """Sends sd_notify messages; silent when not under systemd.

    Parameters
    ----------
    address : str, optional
        Socket path (default ``$NOTIFY_SOCKET``); ``@name`` is an abstract socket.
    """

    def __init__(self, address: str | None = None) -> None:
        addr = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self.address = addr or None
        self._sock: socket.socket | None = None
        if self.address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self.sent: list[str] = []

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *lines: str) -> bool:
        """Send ``KEY=value`` lines in one datagram; False when not under systemd."""
        msg = "\n".join(lines)
        self.sent.append(msg)
        if self._sock is None or self.address is None:
            return False
        target = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            self._sock.sendto(msg.encode(), target)
        except OSError:
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_period_s(env: dict[str, str] | None = None) -> float | None:
    """Half the systemd watchdog interval, seconds; None when there is no watchdog.

    Honours ``$WATCHDOG_PID``: the watchdog is for this process only.
    """
    e = os.environ if env is None else env
    usec = e.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = e.get("WATCHDOG_PID")
    if pid and pid != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None
