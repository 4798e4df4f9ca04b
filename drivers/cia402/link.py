"""One CiA 402 drive on a CANopen bus, supervised: the machinery the ``canopen`` backends share.

:class:`Cia402Link` owns the python-can bus, the :class:`canopen.Network` and the
:class:`canopen.RemoteNode`, and gives the backends (:mod:`drivers.cia402.fence`,
:mod:`drivers.cia402.belt`) an async view of the drive:

- bring-up: NMT PRE-OPERATIONAL, 0x1000 / 0x6502 checks, heartbeat producer 0x1017,
  PDO mapping over SDO (TPDO1 with the statusword and the backend's feedback objects,
  event driven with event timer and inhibit time; TPDO2, when the backend asks for
  inputs, the statusword beside them (the fence's digital inputs 0x60FD: TPDO1 has no
  room left in its 8 bytes), timed like TPDO1; RPDO1 controlword + mode; RPDO2 the
  backend's set-point objects), NMT OPERATIONAL, first TPDO and heartbeat;
- the power state machine (enable / disable / quick stop / fault reset), each
  transition confirmed by the statusword;
- supervision that every wait checks: EMCY -> typed :class:`~drivers.errors.DriveFault`,
  statusword FAULT, heartbeat consumer -> :class:`~drivers.errors.HeartbeatLost`, CAN
  error frames and failed sends -> :class:`~drivers.errors.BusError`, a heartbeat not
  OPERATIONAL (reboot) -> :class:`~drivers.errors.DeviceNotReady`; latched until
  :meth:`Cia402Link.fault_reset`;
- restart (in :meth:`Cia402Link.fault_reset`): a drive that went silent (neither
  heartbeat nor TPDO: a hung drive application) or that rebooted by itself gets an NMT
  reset node, is configured again as at bring-up, and must be homed again
  (:attr:`Cia402Link.restarts` counts the restarts). A drive whose TPDOs still arrive
  while its heartbeat is missing is not restarted: its heartbeat is reported missing.

canopen's calls block: they run in :func:`asyncio.to_thread`. Frames arrive on
python-can's notifier thread and are handed to the loop with
``loop.call_soon_threadsafe``; heartbeats are time-stamped on that thread so a
stalled event loop does not look like a lost heartbeat.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from drivers.cia402.drive import Command, state_of
from drivers.cia402.od import DEVICE_TYPE_402_SERVO, fence_drive_od
from drivers.errors import (
    BusError,
    DeviceNotReady,
    DriveFault,
    DriverTimeout,
    HeartbeatLost,
    IllegalState,
    drive_fault_from_emcy,
)

__all__ = [
    "CanopenLinkConfig",
    "Cia402Backend",
    "Cia402Link",
    "LinkSettings",
    "check_link_settings",
    "state_name",
]

logger = logging.getLogger(__name__)

_T = TypeVar("_T")

_NMT_OPERATIONAL = 5
_NMT_RESET_NODE = 0x81
_FAULT_RESET_S = 0.5  # how long a drive may take to leave FAULT after the reset edge
_BOOT_S = 1.0  # how long a drive may take from NMT reset node to its boot-up message

#: One step toward OPERATION ENABLED from each state: (next state, controlword).
_ENABLE_STEP = {
    "SWITCH ON DISABLED": ("READY TO SWITCH ON", Command.SHUTDOWN.value),
    "READY TO SWITCH ON": ("SWITCHED ON", Command.SWITCH_ON.value),
    "SWITCHED ON": ("OPERATION ENABLED", Command.ENABLE_OPERATION.value),
    "QUICK STOP ACTIVE": ("OPERATION ENABLED", Command.ENABLE_OPERATION.value),
}


def state_name(statusword: int) -> str:
    """CiA 402 state name of a statusword (:func:`drivers.cia402.drive.state_of`)."""
    return state_of(statusword).value


@dataclass(frozen=True)
class CanopenLinkConfig:
    """The CANopen fields of both CiA 402 backend configs, declared once.

    :class:`drivers.cia402.fence.CanopenFenceConfig` and
    :class:`drivers.cia402.belt.CanopenBeltConfig` inherit them (each gives its own
    ``channel`` and ``node_id`` defaults); :func:`check_link_settings` validates them.

    Attributes
    ----------
    interface : str
        python-can interface (``virtual`` in tests and the default station,
        ``socketcan`` on a cell). ``udp_multicast`` is refused (it leaves loopback).
    channel : str
        python-can channel (``virtual``: any name shared with the emulator).
    bitrate : int or None
        Bus bitrate, bit/s (ignored by ``virtual``).
    node_id : int
        CANopen node id of the drive, 1..127.
    counts_per_rev : int
        Encoder counts per motor revolution.
    eds_path : str or None
        The drive's EDS/DCF file; ``None`` uses the built-in dictionary
        (:func:`drivers.cia402.od.fence_drive_od`).
    tpdo_period_s : float
        TPDO1 event timer, seconds (also sent on every change).
    tpdo_inhibit_s : float
        TPDO1 inhibit time, seconds: the least time between two TPDOs, which bounds
        the bus load while the drive moves (0 = none).
    heartbeat_period_s : float
        Drive heartbeat producer time written to 0x1017, seconds.
    heartbeat_timeout_s : float
        Heartbeat consumer time: no heartbeat for this long raises ``HeartbeatLost``.
    sdo_timeout_s : float
        SDO response timeout, seconds.
    """

    # No slots of its own: the backend configs are slotted dataclasses over a slotted
    # device config, and a second base with slots would clash in the instance layout.
    __slots__ = ()

    interface: str = "virtual"
    channel: str = "celld"
    bitrate: int | None = None
    node_id: int = 1
    counts_per_rev: int = 4096
    eds_path: str | None = None
    tpdo_period_s: float = 0.01
    tpdo_inhibit_s: float = 0.002
    heartbeat_period_s: float = 0.05
    heartbeat_timeout_s: float = 0.25
    sdo_timeout_s: float = 0.3


@dataclass(frozen=True, slots=True)
class LinkSettings:
    """What :class:`Cia402Link` needs; the backends' configs carry the same fields.

    Attributes
    ----------
    device : str
        ``"fence 'name'"``-style label for messages.
    interface, channel : str
        python-can interface and channel.
    bitrate : int or None
        Bus bitrate, bit/s.
    node_id : int
        Drive node id, 1..127.
    eds_path : str or None
        Drive EDS/DCF; ``None``: :func:`drivers.cia402.od.fence_drive_od`.
    tpdo_period_s, tpdo_inhibit_s : float
        TPDO1 event timer and inhibit time, seconds.
    heartbeat_period_s, heartbeat_timeout_s : float
        Heartbeat producer time (0x1017) and consumer timeout, seconds.
    sdo_timeout_s : float
        SDO response timeout, seconds.
    """

    device: str
    interface: str
    channel: str
    bitrate: int | None
    node_id: int
    eds_path: str | None
    tpdo_period_s: float
    tpdo_inhibit_s: float
    heartbeat_period_s: float
    heartbeat_timeout_s: float
    sdo_timeout_s: float

    @classmethod
    def of(cls, kind: str, cfg: Any) -> LinkSettings:
        """The CANopen fields of a backend config (fence, belt), labelled ``kind 'name'``."""
        return cls(
            device=f"{kind} {cfg.name!r}", interface=cfg.interface, channel=cfg.channel,
            bitrate=cfg.bitrate, node_id=cfg.node_id, eds_path=cfg.eds_path,
            tpdo_period_s=cfg.tpdo_period_s, tpdo_inhibit_s=cfg.tpdo_inhibit_s,
            heartbeat_period_s=cfg.heartbeat_period_s,
            heartbeat_timeout_s=cfg.heartbeat_timeout_s, sdo_timeout_s=cfg.sdo_timeout_s,
        )


def check_link_settings(kind: str, cfg: Any) -> None:
    """Validate the CANopen fields of a backend config; ``kind`` prefixes messages."""
    if cfg.interface == "udp_multicast":
        raise ValueError(
            f"{kind} config 'interface': 'udp_multicast' sends beyond loopback and is not "
            "allowed; use 'virtual' (simulation) or 'socketcan' (hardware)"
        )
    if not isinstance(cfg.node_id, int) or not 1 <= cfg.node_id <= 127:
        raise ValueError(f"{kind} config 'node_id': expected 1..127, got {cfg.node_id!r}")
    for key in ("tpdo_period_s", "heartbeat_period_s", "heartbeat_timeout_s", "sdo_timeout_s"):
        value = getattr(cfg, key)
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"{kind} config {key!r}: expected a number > 0, got {value!r}")
    if cfg.heartbeat_timeout_s < 2 * cfg.heartbeat_period_s:
        raise ValueError(
            f"{kind} config 'heartbeat_timeout_s' ({cfg.heartbeat_timeout_s}) must be at "
            f"least twice 'heartbeat_period_s' ({cfg.heartbeat_period_s})"
        )
    if not 1 <= round(cfg.heartbeat_period_s * 1000) <= 0xFFFF:
        raise ValueError(f"{kind} config 'heartbeat_period_s': expected 0.001..65.535 s")
    if not 1 <= round(cfg.tpdo_period_s * 1000) <= 0xFFFF:
        raise ValueError(f"{kind} config 'tpdo_period_s': expected 0.001..65.535 s")
    if (not isinstance(cfg.tpdo_inhibit_s, int | float)
            or not 0 <= cfg.tpdo_inhibit_s < cfg.tpdo_period_s):
        raise ValueError(
            f"{kind} config 'tpdo_inhibit_s': expected 0 <= value < tpdo_period_s "
            f"({cfg.tpdo_period_s}), got {cfg.tpdo_inhibit_s!r}"
        )
    if not isinstance(cfg.counts_per_rev, int) or cfg.counts_per_rev <= 0:
        raise ValueError(f"{kind} config 'counts_per_rev': expected an integer > 0, "
                         f"got {cfg.counts_per_rev!r}")


class _BusWatch(can.Listener):
    """Sees what canopen drops: error frames and a dying notifier thread."""

    def __init__(self, report: Callable[[str], None]) -> None:
        self._report = report

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self._report(f"CAN error frame (class 0x{msg.arbitration_id:03X})")

    def on_error(self, exc: Exception) -> None:
        self._report(f"CAN receive failed: {exc}")


class Cia402Link:
    """A supervised CiA 402 drive (one node) for an async backend.

    Parameters
    ----------
    settings : LinkSettings
        Bus, node and timing.
    feedback : tuple of int
        Objects mapped into TPDO1 after the statusword (e.g. ``(0x6064, 0x6061)``).
    setpoints : tuple of int
        Objects mapped into RPDO2 (e.g. ``(0x607A, 0x6081)``).
    modes_mask : int
        Bits of 0x6502 the drive must support.
    inputs : tuple of int
        Objects mapped into TPDO2 after the statusword (e.g. ``(0x60FD,)``, the digital
        inputs); empty (default): TPDO2 stays off.
    """

    def __init__(self, settings: LinkSettings, *, feedback: tuple[int, ...],
                 setpoints: tuple[int, ...], modes_mask: int,
                 inputs: tuple[int, ...] = ()) -> None:
        self.settings = settings
        self._feedback_objects = feedback
        self._input_objects = inputs
        self._setpoint_objects = setpoints
        self._modes_mask = modes_mask
        self._loop: asyncio.AbstractEventLoop | None = None
        # canopen 2.4 is only partly annotated: its objects are handled as Any here.
        self._network: Any = None
        self._node: Any = None
        self._changed = asyncio.Event()
        self._watchdog: asyncio.Task[None] | None = None
        # feedback (event loop only, except the heartbeat stamp)
        self.statusword: int | None = None
        self.values: dict[int, int] = {}
        #: index -> time.monotonic() of the TPDO in which its value last changed
        self.changed_s: dict[int, float] = {}
        self.feedback_s = 0.0
        self.feedback_count = 0  # TPDOs received, to wait for one newer than a command
        self._heartbeat_s: float | None = None
        self._nmt_state: int | None = None
        self._supervise_nmt = False
        # latched failures
        self.fault: DriveFault | None = None
        self._bus_error: str | None = None
        self._heartbeat_lost = False
        self._nmt_lost: str | None = None
        # what we last commanded
        self.controlword = 0
        self.mode = 0
        #: NMT restarts by fault_reset() (the drive lost its configuration and homing).
        self.restarts = 0
        self._needs_restart = False  # a restart began and has not completed
        self._booted = asyncio.Event()

    # -- thread -> loop ----------------------------------------------------------------

    def _post(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # loop closed between check and call
            loop.call_soon_threadsafe(fn, *args)

    def _wake(self) -> None:
        event, self._changed = self._changed, asyncio.Event()
        event.set()

    def _on_tpdo_thread(self, pdo: Any) -> None:
        values = {var.index: int(var.raw) for var in pdo}
        self._post(self._apply_feedback, values)

    def _apply_feedback(self, values: dict[int, int]) -> None:
        now = time.monotonic()
        if 0x6041 in values:
            self.statusword = values[0x6041]
        for index, value in values.items():
            if self.values.get(index) != value or index not in self.changed_s:
                self.changed_s[index] = now
        self.values.update(values)
        self.feedback_s = now
        self.feedback_count += 1
        self._wake()

    def _on_heartbeat_thread(self, state: int) -> None:
        # Stamped here, on the receiving thread: a busy event loop must not look like
        # a missing heartbeat (a float store is atomic under the GIL).
        self._heartbeat_s = time.monotonic()
        self._post(self._apply_heartbeat, state)

    def _apply_heartbeat(self, state: int) -> None:
        self._nmt_state = state
        if state == 0:
            self._booted.set()
        if self._supervise_nmt and state != _NMT_OPERATIONAL and self._nmt_lost is None:
            self._nmt_lost = (
                f"drive of {self.settings.device} left OPERATIONAL (NMT state {state}"
                f"{': rebooted' if state == 0 else ''}); reopen the device"
            )
            logger.error("%s: %s", self.settings.device, self._nmt_lost)
        self._wake()

    def _on_emcy_thread(self, entry: Any) -> None:
        self._post(self._apply_emcy, int(entry.code), int(entry.register))

    def _apply_emcy(self, code: int, register: int) -> None:
        if code & 0xFF00 == 0:
            logger.info("%s: EMCY error reset from the drive", self.settings.device)
            return
        self.fault = drive_fault_from_emcy(self.settings.device, code, register)
        logger.error("%s: %s", self.settings.device, self.fault)
        self._wake()

    def _on_bus_error_thread(self, what: str) -> None:
        self._post(self._apply_bus_error, what)

    def _apply_bus_error(self, what: str) -> None:
        if self._bus_error is None:
            self._bus_error = what
            logger.error("%s: %s on %s", self.settings.device, what, self.settings.channel)
        self._wake()

    # -- blocking calls ----------------------------------------------------------------

    async def blocking(self, what: str, fn: Callable[[], _T]) -> _T:
        """Run a blocking canopen / python-can call in a thread, translating errors."""
        s = self.settings
        try:
            return await asyncio.to_thread(fn)
        except SdoAbortedError as exc:
            raise IllegalState(f"drive of {s.device} refused {what}: {exc}") from exc
        except SdoCommunicationError as exc:
            raise DriverTimeout(
                f"drive of {s.device} {what}", s.sdo_timeout_s,
                f"no SDO answer from node {s.node_id} on {s.interface}:{s.channel} ({exc})",
            ) from exc
        except can.CanError as exc:
            self._apply_bus_error(f"{what} failed: {exc}")
            raise BusError(f"drive of {s.device} {what}: {exc}") from exc
        except canopen.nmt.NmtError as exc:
            raise DeviceNotReady(f"drive of {s.device} {what}: {exc}") from exc
        except KeyError as exc:
            needed = ", ".join(f"0x{i:04X}" for i in (
                0x6040, 0x6041, 0x6060, 0x6061, *self._feedback_objects, *self._setpoint_objects,
                *self._input_objects))
            tpdos = "TPDO1-2" if self._input_objects else "TPDO1"
            raise DeviceNotReady(
                f"drive of {s.device} {what}: object {exc} missing from the object "
                f"dictionary ({s.eds_path or 'built-in'}); the backend needs {needed}, "
                f"{tpdos} and RPDO1-2"
            ) from exc

    def node(self) -> Any:
        """The canopen RemoteNode (for SDO access through :meth:`blocking`)."""
        if self._node is None:
            raise DeviceNotReady(f"{self.settings.device}: not connected")
        return self._node

    async def send_controlword(self, controlword: int, mode: int | None = None) -> None:
        """RPDO1: controlword (0x6040) and mode of operation (0x6060)."""
        node = self.node()
        if mode is not None:
            self.mode = mode
        self.controlword = controlword
        mode_now = self.mode

        def send() -> None:
            rpdo = node.rpdo[1]
            rpdo[0x6040].raw = controlword
            rpdo[0x6060].raw = mode_now
            rpdo.transmit()

        await self.blocking(f"controlword 0x{controlword:04X}", send)

    async def send_setpoints(self, values: Mapping[int, int]) -> None:
        """RPDO2: the set-point objects, ``{index: raw value}``."""
        node = self.node()

        def send() -> None:
            rpdo = node.rpdo[2]
            for index, value in values.items():
                rpdo[index].raw = value
            rpdo.transmit()

        await self.blocking("set-point", send)

    # -- supervision -------------------------------------------------------------------

    def state(self) -> str:
        """CiA 402 state from the last statusword."""
        return "NOT READY TO SWITCH ON" if self.statusword is None else state_name(
            self.statusword
        )

    def raise_latched(self, *, allow_fault: bool = False) -> None:
        """Raise the latched failure, if any (drive faults unless ``allow_fault``)."""
        s = self.settings
        if self._bus_error is not None:
            raise BusError(f"{s.device}: {self._bus_error}; fault_reset() to clear")
        if self._heartbeat_lost:
            raise HeartbeatLost(
                f"{s.device}: no heartbeat from node {s.node_id} for more than "
                f"{s.heartbeat_timeout_s} s"
            )
        if self._nmt_lost is not None:
            raise DeviceNotReady(self._nmt_lost)
        if allow_fault:
            return
        if self.fault is not None:
            raise self.fault
        if self.statusword is not None and self.state() in ("FAULT", "FAULT REACTION ACTIVE"):
            raise DriveFault(f"drive of {s.device} is in FAULT (no EMCY received); "
                             "fault_reset()")

    async def wait(self, predicate: Callable[[int], bool], *, allow_fault: bool = False,
                   require_enabled: bool = False, what: str = "") -> int:
        """Wait until ``predicate(statusword)``; raise on any supervised failure."""
        while True:
            self.raise_latched(allow_fault=allow_fault)
            sw = self.statusword
            if sw is not None:
                if require_enabled and state_name(sw) != "OPERATION ENABLED":
                    raise IllegalState(
                        f"{self.settings.device}: drive left OPERATION ENABLED "
                        f"({state_name(sw)}) while waiting for {what}"
                    )
                if predicate(sw):
                    return sw
            event = self._changed
            await event.wait()

    def interrupt(self) -> None:
        """Wake every wait now (the device is closing); each checks again what it waits
        for."""
        self._wake()

    async def next_event(self) -> None:
        """Return at the next TPDO, heartbeat or supervised failure, raising the latter
        (drive faults excepted: feedback still counts in FAULT)."""
        self.raise_latched(allow_fault=True)
        event = self._changed
        await event.wait()
        self.raise_latched(allow_fault=True)

    async def fresh_feedback(self) -> None:
        """Return once the last TPDO is at most a few event-timer periods old."""
        stale_s = 3 * self.settings.tpdo_period_s + 0.05
        while True:
            self.raise_latched(allow_fault=True)
            if self.statusword is not None and time.monotonic() - self.feedback_s <= stale_s:
                return
            event = self._changed
            await event.wait()

    def require_enabled(self, operation: str) -> None:
        """Raise unless the drive is OPERATION ENABLED and nothing is latched."""
        self.raise_latched()
        if self.state() != "OPERATION ENABLED":
            raise DeviceNotReady(
                f"{self.settings.device} {operation}: drive is {self.state()}, "
                "expected OPERATION ENABLED (call enable())"
            )

    async def _watch_heartbeat(self) -> None:
        timeout = self.settings.heartbeat_timeout_s
        while True:
            await asyncio.sleep(timeout / 4)
            last = self._heartbeat_s
            if last is not None and time.monotonic() - last > timeout and not self._heartbeat_lost:
                self._heartbeat_lost = True
                logger.error("%s: heartbeat lost (node %d, > %.3f s)", self.settings.device,
                             self.settings.node_id, timeout)
                self._wake()

    # -- lifecycle ---------------------------------------------------------------------

    def _object_dictionary(self) -> Any:
        s = self.settings
        if s.eds_path is None:
            return fence_drive_od(s.node_id)
        try:
            return canopen.import_od(s.eds_path, s.node_id)
        except (OSError, ValueError, KeyError) as exc:
            raise DeviceNotReady(
                f"{s.device}: cannot read the drive's EDS/DCF {s.eds_path!r}: {exc}"
            ) from exc

    def _connect(self) -> None:
        s = self.settings
        od = self._object_dictionary()
        kwargs: dict[str, Any] = {"interface": s.interface, "channel": s.channel}
        if s.bitrate is not None:
            kwargs["bitrate"] = s.bitrate
        bus = can.Bus(**kwargs)
        network: Any = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.05
        network.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
        network.listeners.append(_BusWatch(self._on_bus_error_thread))
        network.connect()
        self._network = network
        node: Any = canopen.RemoteNode(s.node_id, od)
        node.sdo.RESPONSE_TIMEOUT = s.sdo_timeout_s
        network.add_node(node)
        node.nmt.add_heartbeat_callback(self._on_heartbeat_thread)
        node.emcy.add_callback(self._on_emcy_thread)
        self._node = node

    def _configure(self) -> None:
        s = self.settings
        node = self.node()
        node.nmt.state = "PRE-OPERATIONAL"
        device_type = int(node.sdo[0x1000].raw)
        if device_type & 0xFFFF != DEVICE_TYPE_402_SERVO & 0xFFFF:
            raise DeviceNotReady(
                f"node {s.node_id} is not a CiA 402 drive (0x1000 = 0x{device_type:08X})"
            )
        modes = int(node.sdo[0x6502].raw)
        if modes & self._modes_mask != self._modes_mask:
            raise DeviceNotReady(
                f"drive node {s.node_id} lacks a needed mode of operation "
                f"(0x6502 = 0x{modes:08X}, need bits 0x{self._modes_mask:08X})"
            )
        node.sdo[0x1017].raw = round(s.heartbeat_period_s * 1000)
        node.tpdo.read()
        node.rpdo.read()
        mapped = {1: (0x6041, *self._feedback_objects)}
        if self._input_objects:
            mapped[2] = (0x6041, *self._input_objects)
        for number, objects in mapped.items():
            tpdo = node.tpdo[number]
            tpdo.clear()
            for index in objects:
                tpdo.add_variable(index)
            tpdo.trans_type = 255
            tpdo.inhibit_time = round(s.tpdo_inhibit_s * 10_000)  # units of 100 us
            tpdo.event_timer = round(s.tpdo_period_s * 1000)
            tpdo.enabled = True
        for number in node.tpdo.map:
            if number not in mapped:
                node.tpdo[number].enabled = False
        for number, objects in ((1, (0x6040, 0x6060)), (2, self._setpoint_objects)):
            rpdo = node.rpdo[number]
            rpdo.clear()
            for index in objects:
                rpdo.add_variable(index)
            rpdo.trans_type = 255
            rpdo.enabled = True
        node.tpdo.save()
        node.rpdo.save()
        for number in mapped:
            tpdo = node.tpdo[number]
            if self._on_tpdo_thread not in tpdo.callbacks:  # configured again by restart()
                tpdo.add_callback(self._on_tpdo_thread)
        node.nmt.state = "OPERATIONAL"

    async def open(self) -> None:
        """Connect, configure and wait for the drive (bound it with a deadline)."""
        self._loop = asyncio.get_running_loop()
        s = self.settings
        try:
            await asyncio.to_thread(self._connect)
        except (can.CanError, OSError, ValueError) as exc:
            raise BusError(f"{s.device}: cannot open CAN {s.interface}:{s.channel}: {exc}"
                           ) from exc
        await self.blocking("configuration", self._configure)
        # The first TPDO and a heartbeat saying OPERATIONAL.
        while (self.statusword is None or self._heartbeat_s is None
               or self._nmt_state != _NMT_OPERATIONAL):
            self.raise_latched(allow_fault=True)
            event = self._changed
            await event.wait()
        self._supervise_nmt = True
        self._nmt_lost = None
        self._watchdog = asyncio.get_running_loop().create_task(
            self._watch_heartbeat(), name=f"{s.device}-heartbeat"
        )
        # A drive found enabled (a re-opened device) keeps running: do not disable it.
        self.controlword = (Command.ENABLE_OPERATION.value
                            if self.state() == "OPERATION ENABLED" else 0)
        self.mode = self.values.get(0x6061, 0)
        logger.info("%s: node %d on %s:%s is %s", s.device, s.node_id, s.interface,
                    s.channel, self.state())

    async def close(self) -> None:
        """Leave the bus; the drive stays as it is. Never raises."""
        watchdog, self._watchdog = self._watchdog, None
        if watchdog is not None:
            watchdog.cancel()
            await asyncio.gather(watchdog, return_exceptions=True)
        network, self._network = self._network, None
        self._node = None
        self._loop = None
        if network is not None:
            try:
                await asyncio.to_thread(network.disconnect)
            except (can.CanError, OSError, RuntimeError) as exc:
                logger.warning("%s: disconnect: %s", self.settings.device, exc)

    # -- power state machine -----------------------------------------------------------

    async def enable(self, mode: int) -> None:
        """Reach OPERATION ENABLED in ``mode`` (0x6060) and wait for 0x6061 to agree."""
        self.raise_latched()
        while (state := self.state()) != "OPERATION ENABLED":
            if state == "NOT READY TO SWITCH ON":
                await self.wait(lambda sw: state_name(sw) != "NOT READY TO SWITCH ON")
                continue
            step = _ENABLE_STEP.get(state)
            if step is None:
                raise IllegalState(f"{self.settings.device}: cannot enable from {state}")
            target, controlword = step
            await self.send_controlword(controlword, mode)
            await self.wait(lambda sw, t=target: state_name(sw) == t,  # type: ignore[misc]
                            what=target)
        if self.values.get(0x6061) != mode:
            await self.set_mode(mode)

    async def set_mode(self, mode: int) -> None:
        """Switch the mode of operation while enabled; wait for 0x6061."""
        await self.send_controlword(Command.ENABLE_OPERATION.value, mode)
        await self.wait(lambda sw: self.values.get(0x6061) == mode, require_enabled=True,
                        what=f"mode {mode}")

    async def disable(self) -> None:
        """Reach SWITCH ON DISABLED (no-op in FAULT)."""
        self.raise_latched(allow_fault=True)
        if self.state() in ("FAULT", "FAULT REACTION ACTIVE", "SWITCH ON DISABLED"):
            return
        await self.send_controlword(Command.DISABLE_VOLTAGE.value)
        await self.wait(lambda sw: state_name(sw) == "SWITCH ON DISABLED",
                        allow_fault=True, what="SWITCH ON DISABLED")

    async def quick_stop(self) -> None:
        """CiA 402 quick stop from OPERATION ENABLED."""
        self.raise_latched(allow_fault=True)
        if self.state() != "OPERATION ENABLED":
            return
        await self.send_controlword(Command.QUICK_STOP.value)
        await self.wait(
            lambda sw: state_name(sw) in ("QUICK STOP ACTIVE", "SWITCH ON DISABLED"),
            allow_fault=True, what="QUICK STOP ACTIVE",
        )

    def _heartbeat_missing(self) -> bool:
        last_hb = self._heartbeat_s
        return last_hb is None or time.monotonic() - last_hb > self.settings.heartbeat_timeout_s

    async def _silent(self) -> bool:
        """The heartbeat is missing and no TPDO arrives for three event-timer periods."""
        if not self._heartbeat_missing():
            return False
        seen = self.feedback_count
        await asyncio.sleep(3 * self.settings.tpdo_period_s + 0.05)
        return self.feedback_count == seen and self._heartbeat_missing()

    async def restart(self) -> None:
        """NMT reset node, wait for the boot-up, configure the drive again and wait for
        it to be OPERATIONAL with fresh feedback (the drive must be homed again)."""
        s = self.settings
        node = self.node()
        self._needs_restart = True
        self._supervise_nmt = False
        self._booted.clear()
        logger.warning("%s: restarting node %d (NMT reset node)", s.device, s.node_id)
        await self.blocking("NMT reset node", lambda: node.nmt.send_command(_NMT_RESET_NODE))
        try:
            async with asyncio.timeout(_BOOT_S):
                await self._booted.wait()
        except TimeoutError as exc:
            raise HeartbeatLost(f"{s.device}: node {s.node_id} sent no boot-up within "
                                f"{_BOOT_S} s of an NMT reset node") from exc
        self.statusword = None
        await self.blocking("configuration", self._configure)
        seen = self.feedback_count
        try:
            async with asyncio.timeout(max(_BOOT_S, 4 * s.heartbeat_timeout_s)):
                while (self.feedback_count == seen or self._nmt_state != _NMT_OPERATIONAL
                       or self._heartbeat_missing()):
                    event = self._changed
                    await event.wait()
        except TimeoutError as exc:
            raise HeartbeatLost(f"{s.device}: node {s.node_id} did not come back "
                                "OPERATIONAL after its restart") from exc
        self._heartbeat_lost = False
        self._nmt_lost = None
        self._bus_error = None
        self._supervise_nmt = True
        self._needs_restart = False
        self.controlword = 0
        self.mode = self.values.get(0x6061, 0)
        self.restarts += 1
        logger.info("%s: node %d restarted and configured, %s", s.device, s.node_id,
                    self.state())

    async def fault_reset(self) -> None:
        """Clear latched errors and the drive fault; end SWITCH ON DISABLED.

        A silent or rebooted drive is restarted first (:meth:`restart`)."""
        s = self.settings
        last_hb = self._heartbeat_s
        if self._needs_restart or self._nmt_lost is not None or (
                self._heartbeat_lost and await self._silent()):
            await self.restart()
        if self._heartbeat_lost:
            if last_hb is None or time.monotonic() - last_hb > s.heartbeat_timeout_s:
                raise HeartbeatLost(f"{s.device}: heartbeat of node {s.node_id} is still "
                                    "missing")
            self._heartbeat_lost = False
        self._bus_error = None
        # Always run the reset sequence: an EMCY can arrive before the statusword that
        # shows FAULT, so the cached state may be stale. Disable voltage, then the rising
        # edge of bit 7; accept only a statusword sent after the command.
        sent_after = self.feedback_count
        await self.send_controlword(Command.DISABLE_VOLTAGE.value)
        await self.send_controlword(Command.FAULT_RESET.value)
        try:
            async with asyncio.timeout(_FAULT_RESET_S):
                await self.wait(
                    lambda sw: self.feedback_count > sent_after
                    and state_name(sw) == "SWITCH ON DISABLED",
                    allow_fault=True, what="fault reset",
                )
        except TimeoutError as exc:
            if self.state() in ("FAULT", "FAULT REACTION ACTIVE"):
                code = self.fault.code if self.fault is not None else 0
                raise drive_fault_from_emcy(s.device, code) if code else DriveFault(
                    f"drive of {s.device} is still in FAULT after a fault reset: "
                    "the cause persists"
                ) from exc
            raise
        finally:
            await self.send_controlword(Command.DISABLE_VOLTAGE.value)
        self.fault = None
        logger.info("%s: fault reset, drive is %s", s.device, self.state())


class Cia402Backend:
    """Mixin of the ``canopen`` backends: the device opens and closes its drive's link.

    Put it before the interface (``class CanopenBelt(Cia402Backend, BeltDrive)``) and
    build ``self._link`` with :meth:`_make_link` in ``__init__``.
    """

    kind: ClassVar[str]
    _link: Cia402Link

    def _make_link(self, config: Any, *, feedback: tuple[int, ...],
                   setpoints: tuple[int, ...], modes_mask: int,
                   inputs: tuple[int, ...] = ()) -> Cia402Link:
        """The link to the drive that ``config`` (a ``canopen`` backend config) names."""
        return Cia402Link(LinkSettings.of(self.kind, config), feedback=feedback,
                          setpoints=setpoints, modes_mask=modes_mask, inputs=inputs)

    async def _open(self) -> None:
        await self._link.open()

    async def _close(self) -> None:
        await self._link.close()
