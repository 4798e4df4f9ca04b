"""The station runner: the async I/O shell around the pure state machine.

One :class:`StationRunner` per station (:mod:`celld.station.runner`: the loop, its
jobs, the lifecycle, telemetry). The other rooms:

* :mod:`celld.station.cycle`: one part, from arrival to leaving (settle, sense, push,
  eject or reject, recover from a device fault);
* :mod:`celld.station.commands`: the Zenoh command handlers;
* :mod:`celld.station.persistence`: counters and the selected part on disk;
* :mod:`celld.station.alarms`: the alarm list, its persisted history, what raises an
  alarm and the stop reason.

Every decision about the station's state is :func:`celld.machine.step`'s; the runner
feeds it what happened and does what the current phase asks.
"""

from celld.station.runner import StationRunner, Telemetry

__all__ = ["StationRunner", "Telemetry"]
