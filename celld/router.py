"""The cell's router: a Zenoh session in router mode that the cell's daemons and clients
connect to (``celld router``).

Daemons on several station computers connect to it (``[zenoh] mode = "client"``,
``connect = ["tcp/ROUTER:7447"]`` or ``celld run --connect``); ``celld ctl`` and the
other clients connect to it too. It is Zenoh's own router, only configured the celld
way (:func:`celld.bus.session_config`): explicit listen endpoints (loopback unless the
file's ``[zenoh] allow_listen`` names the cell network's address), multicast and gossip
scouting off, the message size cap. In deployment the same cell can run on the
``zenohd`` binary instead (``configs/zenohd.json5``: TLS and access control); nothing in
a daemon or a client depends on which router it is.

Life cycle: open the session (a port in use or a bad certificate: ``OSError``, exit 1),
log ``router ready`` with the endpoints and the router's id, ``READY=1`` to systemd, then
log every station that comes and goes in any cell (its ``celld/<cell>/<station>/alive``
token), until SIGTERM / SIGINT: ``STOPPING=1``, the session closes, exit 0. Under a
systemd watchdog it pings at half of ``WatchdogSec``.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Sequence
from typing import Any

import structlog
import zenoh

from celld.bus import open_session, session_config, undeclare_all
from celld.config import ZenohConfig
from celld.systemd import Notifier, watchdog_period_s

__all__ = ["Router", "router_config"]

log = structlog.get_logger("celld.router")

#: Every station's liveliness token in every cell (see celld.bus).
ALIVE_KEYS = "celld/*/*/alive"


def router_config(listen: Sequence[str], *, config_file: str | None = None) -> zenoh.Config:
    """The router session's configuration: router mode on ``listen``, connecting nowhere,
    scouting off, over the optional JSON5 ``config_file``."""
    return session_config(ZenohConfig(mode="router", listen=tuple(listen), connect=()),
                          config_file=config_file)


class Router:
    """A running router; :meth:`run` blocks until :meth:`stop`.

    Parameters
    ----------
    listen : sequence of str
        Listen endpoints, already checked (:func:`celld.endpoints.endpoint_problem`).
    config_file : str, optional
        Zenoh JSON5 applied first (TLS certificates, access control).
    notifier : Notifier, optional
    """

    def __init__(self, listen: Sequence[str], *, config_file: str | None = None,
                 notifier: Notifier | None = None) -> None:
        if not listen:
            raise ValueError("a router needs at least one listen endpoint")
        self.listen = tuple(listen)
        self.config_file = config_file
        self.notifier = notifier or Notifier()
        self._stop = threading.Event()

    def stop(self) -> None:
        """Ask :meth:`run` to return (safe from a signal handler or another thread)."""
        self._stop.set()

    def run(self) -> int:
        """Serve until :meth:`stop`; the exit code (0).

        Raises
        ------
        OSError
            The session could not be opened (e.g. an endpoint in use).
        """
        session = open_session(router_config(self.listen, config_file=self.config_file))
        try:
            watch = session.liveliness().declare_subscriber(ALIVE_KEYS, _log_station,
                                                            history=True)
            log.info("router ready", listen=list(self.listen), zid=str(session.zid()),
                     config_file=self.config_file)
            self.notifier.ready(f"routing on {', '.join(self.listen)}")
            period = watchdog_period_s()
            while not self._stop.wait(period if period is not None else 1.0):
                if period is not None:
                    self.notifier.watchdog()
            self.notifier.stopping("stopping")
            undeclare_all((watch,))
        finally:
            with contextlib.suppress(zenoh.ZError):
                session.close()  # type: ignore[no-untyped-call]  # zenoh stub lacks types
        log.info("router stopped")
        return 0


def _log_station(sample: Any) -> None:  # a Zenoh thread
    _, cell, station, _ = str(sample.key_expr).split("/")
    if sample.kind == zenoh.SampleKind.PUT:
        log.info("station alive", cell=cell, station=station)
    else:
        log.info("station gone", cell=cell, station=station)
