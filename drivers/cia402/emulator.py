"""A simulated CiA 402 servo drive on a python-can ``virtual`` bus.

The emulator is a :class:`canopen.LocalNode` serving :func:`drivers.cia402.od.fence_drive_od`
on its own :class:`canopen.Network`. It moves a :class:`~drivers.world.FencePlant`
and is what the ``canopen`` fence backend talks to in tests and in the simulated
default station: every command and every reading crosses the bus as real CANopen
frames (SDO, NMT, RPDO, TPDO, heartbeat, EMCY).

What it implements
------------------
- NMT slave with boot-up message and heartbeat producer (0x1017); NMT reset node
  (0x81) restarts the drive (:meth:`Cia402Emulator.reboot`).
- PDOs as configured by the master over SDO: RPDOs written into the dictionary
  (so they drive the state machine exactly like SDO writes), TPDOs sent on change
  (transmission type 254/255, no faster than the inhibit time 0x1800:3) and every
  event-timer period (0x1800:5) while OPERATIONAL.
- The CiA 402 power state machine of :mod:`drivers.cia402.drive` (the table and its
  pure step) driven by the controlword (0x6040), reported in the statusword (0x6041),
  including quick stop and fault reset (rising edge of bit 7); this module adds what
  the transitions do to the motion (leaving OPERATION ENABLED halts the plant).
- Profile position mode (0x6060 = 1): new set-point handshake (controlword bit 4,
  statusword bit 12 set-point acknowledge), change set immediately (bit 5),
  absolute / relative (bit 6), halt (bit 8), target reached (statusword bit 10).
- Homing mode (0x6060 = 6): method 35 (current position is home) or any other
  method as "home switch at ``home_switch_deg``": the joint moves there at
  0x6099:1, then position actual = home offset (0x607C); statusword bit 12
  (homing attained) with bit 10.
- Digital inputs (0x60FD): when the plant is also an :class:`~drivers.world.InputPlant`
  (the stop photo-eyes of :class:`drivers.eyes.StopEyes`), its word is read every tick
  and sent in whichever TPDO the master mapped it into, on change; otherwise 0.
- Units: position counts = (plant angle - home reference) x counts per degree.

Fault injection (what tests use; each reaches the master only through the bus)
-----------------------------------------------------------------------------
- :meth:`Cia402Emulator.inject_fault`: FAULT state, 0x603F / 0x1001 set, EMCY sent.
- :meth:`Cia402Emulator.send_emcy`: an EMCY frame without a state change.
- :meth:`Cia402Emulator.stop_heartbeat` / :meth:`Cia402Emulator.resume_heartbeat`.
- :meth:`Cia402Emulator.refuse_target`: set-points are acknowledged, never reached
  (``once``: only the next one, a drive that misses one target and then works).
- :meth:`Cia402Emulator.miss_target`: "target reached" reported short of the target.
- :meth:`Cia402Emulator.fail_homing`: homing ends with the homing-error bit.
- :meth:`Cia402Emulator.send_error_frame`: a CAN error frame (bus-off) on the bus.
- :meth:`Cia402Emulator.freeze`: the drive goes silent (no TPDO, no heartbeat, no SDO):
  a hung drive application. What a real drive does then: its CANopen stack still takes
  NMT commands, so an NMT *reset node* (0x81) restarts it like a power cycle (boot-up,
  PRE-OPERATIONAL, PDO mapping and homing lost); a fault reset cannot reach it (the
  controlword arrives by SDO or RPDO, which it ignores). The emulator clears the
  freeze on reset node, and so does :meth:`Cia402Emulator.reboot` (a power cycle).
- :meth:`Cia402Emulator.reboot`: a power cycle: boot-up frame, PRE-OPERATIONAL, PDO
  mapping and homing lost, SWITCH ON DISABLED.
"""

from __future__ import annotations

import contextlib
import logging
import struct
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import can
import canopen

from drivers.cia402 import drive
from drivers.cia402.drive import (
    CW_HALT,
    CW_NEW_SETPOINT,
    CW_RELATIVE,
    MODE_HOMING,
    MODE_PP,
    MODE_PV,
    SW_BIT12,
    SW_BIT13,
    SW_REMOTE,
    SW_TARGET_REACHED,
    Command,
    DriveEvent,
)
from drivers.cia402.od import fence_drive_od
from drivers.emulator import Emulator
from drivers.fence import AxisState
from drivers.world import BeltPlant, FencePlant, InputPlant, check_plant

if TYPE_CHECKING:
    from drivers.cia402.belt import CanopenBeltConfig
    from drivers.cia402.fence import CanopenFenceConfig

__all__ = [
    "Cia402BeltEmulator",
    "Cia402BeltEmulatorConfig",
    "Cia402Emulator",
    "Cia402EmulatorConfig",
]

logger = logging.getLogger(__name__)

S = AxisState


def _answering(backend: Any, units: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """Emulator settings from a ``canopen`` backend config: bus, node id and units."""
    copied = ("channel", "interface", "node_id", "counts_per_rev", units)
    return {**{key: getattr(backend, key) for key in copied}, **overrides}
#: The states the motion runs in: leaving them halts the plant.
_MOVING_STATES = (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE)


@dataclass(frozen=True, slots=True)
class Cia402EmulatorConfig:
    """Settings of the simulated drive.

    Attributes
    ----------
    channel : str
        python-can channel name (for ``virtual``: any string; one per station).
    interface : str
        python-can interface; ``virtual`` on these machines.
    node_id : int
        CANopen node id, 1..127.
    counts_per_rev : int
        Encoder counts per motor revolution.
    gear_ratio : float
        Motor revolutions per joint revolution.
    encoder_offset_counts : int
        Position actual value at plant angle 0 before homing (a real encoder
        powers up anywhere).
    home_switch_deg : float
        Plant angle of the home switch, degrees.
    tick_s : float
        Period of the drive's control loop thread, seconds.
    """

    channel: str = "celld-fence"
    interface: str = "virtual"
    node_id: int = 1
    counts_per_rev: int = 4096
    gear_ratio: float = 10.0
    encoder_offset_counts: int = 0
    home_switch_deg: float = 0.0
    tick_s: float = 0.002

    def __post_init__(self) -> None:
        if self.interface == "udp_multicast":
            raise ValueError("emulator config 'interface': 'udp_multicast' leaves loopback; "
                             "use 'virtual'")
        if not 1 <= self.node_id <= 127:
            raise ValueError(f"emulator config 'node_id': expected 1..127, got {self.node_id}")
        if self.counts_per_rev <= 0 or self.gear_ratio <= 0:
            raise ValueError("emulator config: counts_per_rev and gear_ratio must be > 0")
        if self.tick_s <= 0:
            raise ValueError(f"emulator config 'tick_s': expected > 0, got {self.tick_s}")

    @property
    def counts_per_deg(self) -> float:
        """Encoder counts per joint degree."""
        return self.counts_per_rev * self.gear_ratio / 360.0

    @classmethod
    def matching(cls, axis: CanopenFenceConfig, **overrides: Any) -> Cia402EmulatorConfig:
        """The emulator config that answers a ``canopen`` fence backend configured as ``axis``.

        Bus, node id and units are copied; ``overrides`` sets the rest (e.g.
        ``home_switch_deg``, ``encoder_offset_counts``).
        """
        return cls(**_answering(axis, "gear_ratio", overrides))


class Cia402Emulator(Emulator):
    """A CiA 402 profile-position drive on a virtual CAN bus, moving a plant.

    Parameters
    ----------
    config : Cia402EmulatorConfig
        Bus, node id and units.
    plant : FencePlant
        The joint the drive moves; if it is also an :class:`~drivers.world.InputPlant`,
        the drive's digital inputs (0x60FD) are its word.

    Notes
    -----
    Thread model: python-can's notifier thread delivers frames (SDO, NMT, RPDO) to
    the :class:`canopen.LocalNode` callbacks; a control-loop thread samples the plant
    every ``tick_s`` and sends TPDOs. Both take ``self._lock``.
    """

    #: The plant protocol the drive moves.
    plant_protocol: type = FencePlant

    def __init__(self, config: Cia402EmulatorConfig, plant: Any) -> None:
        check_plant(plant, self.plant_protocol)
        super().__init__()
        self.config = config
        self._plant = plant
        self._inputs: InputPlant | None = plant if isinstance(plant, InputPlant) else None
        self._lock = threading.RLock()
        self._network: Any = None
        # canopen 2.4 is only partly annotated: its objects are handled as Any here.
        self._node: Any = cast(
            Any, canopen.LocalNode(config.node_id, fence_drive_od(config.node_id))
        )
        # drive state: powered on, self-test passed
        self._state = drive.step(drive.POWER_ON, DriveEvent.SELF_TEST_PASSED)
        self._controlword = 0
        self._mode = 0
        self._bits = 0  # bits 10, 12, 13
        self._moving = False
        self._homing = False
        self._reference_counts = float(config.encoder_offset_counts)  # counts at plant 0
        self._error_code = 0
        self._error_register = 0
        # PDO transmission
        self._tpdos: list[Any] = []
        self._last_sent: dict[int, tuple[bytes, float]] = {}
        # injected faults
        self._refuse_target = False
        self._refuse_once = False
        self._stuck = False  # the set-point in progress is refused (never reached)
        self._miss_deg = 0.0
        self._fail_homing = False
        self._fault_persists = False
        self._frozen = False
        self._heartbeat_suppressed = False
        self._powered = False  # started once (a later start is a power-up)
        self._node.add_write_callback(self._on_write)
        self._node.add_read_callback(self._on_read)

    # -- lifecycle (start / close / context manager: drivers.emulator.Emulator) ---------

    def _thread_name(self) -> str:
        return f"cia402-emulator-{self.config.node_id}"

    def _attach(self) -> None:
        """Connect to the bus, boot (boot-up frame) and enter PRE-OPERATIONAL."""
        bus = can.Bus(interface=self.config.interface, channel=self.config.channel)
        network: Any = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.05
        network.connect()
        if self._powered:  # started again after close(): powered up again
            self._power_on()
        self._powered = True
        network.add_node(self._node)
        network.subscribe(0, self._on_nmt)
        self._network = network
        self._node.nmt.state = "INITIALISING"  # sends the boot-up message
        self._node.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat (0x1017)
        logger.info("CiA 402 emulator node %d on %s:%s started", self.config.node_id,
                    self.config.interface, self.config.channel)

    def _detach(self) -> None:
        network, self._network = self._network, None
        if network is not None:
            self._node.nmt.stop_heartbeat()
            with contextlib.suppress(KeyError):  # start() may attach the node again
                del network[self.config.node_id]
            network.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
            network.disconnect()

    # -- fault injection ---------------------------------------------------------------

    def inject_fault(self, code: int = 0x2310, register: int = 0x03, *,
                     persistent: bool = False) -> None:
        """Trip into FAULT (motor off), set 0x603F / 0x1001 and send the EMCY.

        ``persistent``: the cause stays, so fault resets are refused (the EMCY is
        repeated) until :meth:`clear_fault_cause`.
        """
        with self._lock:
            self._fault_persists = persistent
            self._trip()
            self._error_code = code
            self._error_register = register | 0x01
        self._send_emcy(code, register | 0x01)
        self._send_tpdos(force=True)

    def clear_fault_cause(self) -> None:
        """The cause of a persistent fault is gone; the next fault reset succeeds."""
        with self._lock:
            self._fault_persists = False

    def send_emcy(self, code: int, register: int = 0x01) -> None:
        """Send an EMCY frame without changing state (e.g. a warning)."""
        self._send_emcy(code, register)

    def stop_heartbeat(self) -> None:
        """Stop producing heartbeats (a cable fault the drive does not notice)."""
        with self._lock:
            self._heartbeat_suppressed = True
            self._node.nmt.stop_heartbeat()

    def resume_heartbeat(self) -> None:
        """Produce heartbeats again at the configured period."""
        with self._lock:
            self._heartbeat_suppressed = False
            period_ms = int(self._node.sdo[0x1017].raw)
            self._node.nmt.start_heartbeat(period_ms)

    def refuse_target(self, refuse: bool = True, *, once: bool = False) -> None:
        """Acknowledge set-points but never move toward them (a stuck axis); ``once``:
        only the next set-point (or homing), then the drive works again."""
        with self._lock:
            self._refuse_target = refuse
            self._refuse_once = refuse and once

    def fail_homing(self, fail: bool = True) -> None:
        """Homing ends with statusword bit 13 (homing error) instead of bit 12."""
        with self._lock:
            self._fail_homing = fail

    def miss_target(self, by_deg: float) -> None:
        """Stop ``by_deg`` short of every target yet report target reached (0: off)."""
        with self._lock:
            self._miss_deg = float(by_deg)

    def send_error_frame(self) -> None:
        """Put a CAN error frame (SocketCAN class: bus-off) on the bus."""
        network = self._network
        if network is None or network.bus is None:
            raise RuntimeError("emulator is not started")
        network.bus.send(can.Message(is_error_frame=True, arbitration_id=0x040,
                                     is_extended_id=False, data=bytes(8)))

    def freeze(self) -> None:
        """Go silent: no TPDOs, no heartbeat, no SDO answers (a crashed drive)."""
        with self._lock:
            self._frozen = True
            self._node.nmt.stop_heartbeat()
            network = self._network
            if network is not None:
                network.unsubscribe(self._node.sdo.rx_cobid)

    def reboot(self) -> None:
        """Power-cycle the drive: configuration and homing lost, boot-up, PRE-OPERATIONAL
        (a frozen drive runs again)."""
        self._power_on()
        self._node.nmt.state = "INITIALISING"
        self._node.nmt.state = "PRE-OPERATIONAL"

    def _power_on(self) -> None:
        """What a power cycle clears (before the boot-up)."""
        with self._lock:
            if self._frozen:
                self._frozen = False
                network = self._network
                if network is not None:
                    network.subscribe(self._node.sdo.rx_cobid, self._node.sdo.on_request)
            self._stuck = False
            with contextlib.suppress(Exception):  # the plant may be what failed
                self._halt_motion()
            self._node.nmt.stop_heartbeat()
            self._node.data_store.clear()
            self._tpdos = []
            self._last_sent.clear()
            self._state = drive.step(drive.POWER_ON, DriveEvent.SELF_TEST_PASSED)
            self._controlword = 0
            self._mode = 0
            self._bits = 0
            self._moving = self._homing = False
            self._reference_counts = float(self.config.encoder_offset_counts)
            self._error_code = self._error_register = 0

    # -- introspection (tests) ---------------------------------------------------------

    @property
    def state(self) -> str:
        """CiA 402 state name, e.g. ``"OPERATION ENABLED"``."""
        with self._lock:
            return self._state.value

    @property
    def nmt_state(self) -> str:
        """NMT state name, e.g. ``"OPERATIONAL"``."""
        return str(self._node.nmt.state)

    def position_counts(self) -> int:
        """Position actual value (0x6064), counts."""
        with self._lock:
            return self._position_counts()

    # -- what the plant is (overridden by the belt drive) -------------------------------

    def _halt_motion(self) -> None:
        self._plant.halt_fence()

    def _velocity_counts(self) -> int:
        return 0

    def _on_enabled(self) -> None:
        """Entered OPERATION ENABLED."""
        self._bits |= SW_TARGET_REACHED

    # -- internals ---------------------------------------------------------------------

    def _position_counts(self) -> int:
        angle = float(self._plant.fence_angle_deg())
        return round(angle * self.config.counts_per_deg + self._reference_counts)

    def _counts_to_deg(self, counts: float) -> float:
        return (counts - self._reference_counts) / self.config.counts_per_deg

    def _statusword(self) -> int:
        return drive.statusword(self._state) | SW_REMOTE | self._bits

    def _value(self, index: int) -> int | None:
        if index == 0x6041:
            return self._statusword()
        if index == 0x6064:
            return self._position_counts()
        if index == 0x6061:
            return self._mode
        if index == 0x603F:
            return self._error_code
        if index == 0x1001:
            return self._error_register
        if index == 0x606C:
            return self._velocity_counts()
        if index == 0x60FD:
            return 0 if self._inputs is None else int(self._inputs.digital_inputs())
        return None

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self._lock:
            return self._value(index)

    def _raw(self, index: int, subindex: int = 0) -> int:
        obj: Any = self._node.object_dictionary[index]
        if isinstance(obj, canopen.objectdictionary.ODRecord):
            obj = obj[subindex]
        try:
            data = self._node.data_store[index][subindex]
        except KeyError:
            return int(obj.default or 0)
        return int(obj.decode_raw(data))

    def _internal_fault(self, exc: Exception) -> None:
        """A plant call failed: trip like a drive whose firmware hit an error (EMCY 0x6100)."""
        if self._state is S.FAULT and self._error_code == 0x6100:
            return  # already tripped; the plant is still failing
        logger.error("CiA 402 emulator node %d: internal error, FAULT: %r",
                     self.config.node_id, exc)
        self._trip()
        self._error_code, self._error_register = 0x6100, 0x01
        self._send_emcy(0x6100, 0x01)

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        with self._lock:
            if index == 0x6040:
                (value,) = struct.unpack_from("<H", data)
                try:
                    self._on_controlword(value)
                except Exception as exc:  # a plant error must not kill the bus thread
                    self._internal_fault(exc)
            elif index == 0x6060:
                (mode,) = struct.unpack_from("<b", data)
                if mode != self._mode:
                    self._mode = mode
                    self._bits &= ~(SW_BIT12 | SW_BIT13)
            elif index == 0x1017 and self._heartbeat_suppressed:
                # NmtSlave.on_write restarts the heartbeat; keep the fault injected.
                threading.Timer(0.0, self._node.nmt.stop_heartbeat).start()

    def _on_controlword(self, cw: int) -> None:
        previous, self._controlword = self._controlword, cw
        state = self._state
        command = drive.command_of(state, cw, previous)
        if command is Command.FAULT_RESET and self._fault_persists:
            self._send_emcy(self._error_code, self._error_register)
            return
        try:
            new = drive.step(state, command)
        except drive.IllegalDriveTransition as exc:
            logger.debug("CiA 402 emulator node %d: controlword 0x%04X ignored: %s",
                         self.config.node_id, cw, exc)
            return  # a drive ignores a command its state does not accept
        if new is state:
            if state is S.OPERATION_ENABLED:
                self._operate(cw, previous)
            return
        if state in _MOVING_STATES and new is not S.OPERATION_ENABLED:
            self._halt_motion()
            self._moving = False
            if new is S.SWITCH_ON_DISABLED:
                self._homing = False
        self._state = new
        if new is S.OPERATION_ENABLED:
            self._on_enabled()
        elif state is S.FAULT:  # fault reset (15)
            self._error_code = 0
            self._error_register = 0
            self._send_emcy(0, 0)  # EMCY "error reset / no error"

    def _trip(self) -> None:
        """A fault (13): the reaction halts the plant (14: done at once) and ends in FAULT."""
        with contextlib.suppress(Exception):  # the plant may be what failed
            self._halt_motion()
        self._moving = self._homing = False
        if self._state is not S.FAULT:
            reacting = drive.step(self._state, DriveEvent.FAULT)
            self._state = drive.step(reacting, DriveEvent.FAULT_REACTION_DONE)

    def _operate(self, cw: int, previous: int) -> None:
        rising = bool(cw & CW_NEW_SETPOINT) and not previous & CW_NEW_SETPOINT
        if cw & CW_HALT:
            if self._moving or self._homing:
                self._halt_motion()
                self._homing = False
            return
        if self._mode == MODE_PP:
            if rising:
                target = self._raw(0x607A)
                if cw & CW_RELATIVE:
                    target += self._position_counts()
                velocity = self._raw(0x6081) / self.config.counts_per_deg
                self._bits = (self._bits | SW_BIT12) & ~SW_TARGET_REACHED
                if velocity <= 0:
                    return
                self._stuck = self._take_refusal()
                if not self._stuck:
                    goal_deg = self._counts_to_deg(target)
                    here_deg = self._plant.fence_angle_deg()
                    if self._miss_deg:
                        step = self._miss_deg if goal_deg > here_deg else -self._miss_deg
                        goal_deg -= step
                    self._plant.command_fence(goal_deg, velocity)
                self._moving = True
            elif not cw & CW_NEW_SETPOINT:
                self._bits &= ~SW_BIT12
        elif self._mode == MODE_HOMING and rising:
            self._bits &= ~(SW_BIT12 | SW_BIT13 | SW_TARGET_REACHED)
            if self._fail_homing:
                self._bits |= SW_BIT13 | SW_TARGET_REACHED
                return
            method = self._raw(0x6098)
            if method == 35:
                self._finish_homing()
            else:
                speed = self._raw(0x6099, 1) / self.config.counts_per_deg
                if speed <= 0:
                    self._bits |= SW_BIT13 | SW_TARGET_REACHED  # homing error
                    return
                self._stuck = self._take_refusal()
                if not self._stuck:
                    self._plant.command_fence(self.config.home_switch_deg, speed)
                self._homing = True

    def _take_refusal(self) -> bool:
        """Whether this set-point is refused (a one-shot refusal is used up)."""
        refused = self._refuse_target
        if refused and self._refuse_once:
            self._refuse_target = self._refuse_once = False
        return refused

    def _finish_homing(self) -> None:
        # The current plant angle becomes the home offset (0x607C) in counts.
        home_offset = self._raw(0x607C)
        angle = self._plant.fence_angle_deg()
        if self._raw(0x6098) != 35:
            angle = self.config.home_switch_deg
        self._reference_counts = home_offset - angle * self.config.counts_per_deg
        self._homing = False
        self._bits |= SW_BIT12 | SW_TARGET_REACHED

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        # NmtSlave.on_command (subscribed first) has already changed the state.
        command, node = data[0], data[1]
        if command == 0x81 and node in (0, self.config.node_id):  # reset node
            logger.info("CiA 402 emulator node %d: NMT reset node", self.config.node_id)
            self.reboot()
            return
        if self._node.nmt.state == "OPERATIONAL":
            with self._lock:
                self._node.rpdo.read()
                for rpdo in self._node.rpdo.map.values():
                    if rpdo.enabled and self._on_rpdo not in rpdo.callbacks:
                        rpdo.add_callback(self._on_rpdo)
                self._node.tpdo.read()
                self._tpdos = [t for t in self._node.tpdo.map.values() if t.enabled]
                self._last_sent.clear()
            if self._heartbeat_suppressed or self._frozen:
                self._node.nmt.stop_heartbeat()

    def _on_rpdo(self, pdo: Any) -> None:
        if self._frozen:
            return
        for var in pdo:
            self._node.set_data(var.index, var.subindex, bytes(var.get_data()))

    def _send_emcy(self, code: int, register: int) -> None:
        if self._network is None:
            return
        try:
            self._node.emcy.send(code, register)
        except can.CanError as exc:
            logger.warning("emulator: EMCY not sent: %s", exc)

    def _send_tpdos(self, force: bool = False) -> None:
        if self._frozen or self._network is None or self._node.nmt.state != "OPERATIONAL":
            return
        now = time.monotonic()
        for tpdo in self._tpdos:
            with self._lock:
                for var in tpdo:
                    value = self._value(var.index)
                    if value is None:
                        value = self._raw(var.index, var.subindex)
                    var.raw = value
                payload = bytes(tpdo.data)
            last = self._last_sent.get(tpdo.cob_id)
            timer_s = (tpdo.event_timer or 0) / 1000.0
            inhibit_s = (tpdo.inhibit_time or 0) / 10_000.0  # 0x1800:3 is in 100 us
            due = force or last is None or (
                now - last[1] >= inhibit_s
                and (last[0] != payload or (timer_s > 0 and now - last[1] >= timer_s))
            )
            if due:
                try:
                    tpdo.transmit()
                except can.CanError as exc:
                    logger.warning("emulator: TPDO not sent: %s", exc)
                    continue
                self._last_sent[tpdo.cob_id] = (payload, now)

    def _run(self) -> None:
        while not self._stop.wait(self.config.tick_s):
            try:
                self._tick()
            except Exception as exc:  # the control loop must survive a failing plant
                with self._lock:
                    self._internal_fault(exc)

    def _tick(self) -> None:
        with self._lock:
            if self._frozen:
                return
            self._update_motion()
        self._send_tpdos()

    def _update_motion(self) -> None:
        """One control-loop step (lock held): follow the plant, set statusword bits."""
        moving = bool(self._plant.fence_moving())
        if self._homing and not moving and not self._stuck:
            self._finish_homing()
        elif self._moving and not moving and not self._stuck:
            self._moving = False
            if self._state is S.OPERATION_ENABLED:
                self._bits |= SW_TARGET_REACHED
        elif (self._controlword & CW_HALT and not moving
              and self._state is S.OPERATION_ENABLED):
            self._moving = False
            self._bits |= SW_TARGET_REACHED


@dataclass(frozen=True, slots=True)
class Cia402BeltEmulatorConfig(Cia402EmulatorConfig):
    """Settings of the simulated belt drive.

    Attributes
    ----------
    mm_per_rev : float
        Belt travel per motor revolution (gearbox and roller included), mm.
    """

    channel: str = "celld-belt"
    node_id: int = 2
    mm_per_rev: float = 100.0

    def __post_init__(self) -> None:
        Cia402EmulatorConfig.__post_init__(self)
        if not self.mm_per_rev > 0:
            raise ValueError(f"emulator config 'mm_per_rev': expected > 0, got {self.mm_per_rev}")

    @property
    def counts_per_mm(self) -> float:
        """Encoder counts per mm of belt travel."""
        return self.counts_per_rev / self.mm_per_rev

    @classmethod
    def for_belt(cls, belt: CanopenBeltConfig, **overrides: Any) -> Cia402BeltEmulatorConfig:
        """The emulator config that answers a ``canopen`` belt backend configured as ``belt``."""
        return cls(**_answering(belt, "mm_per_rev", overrides))


class Cia402BeltEmulator(Cia402Emulator):
    """A CiA 402 drive in profile velocity mode moving a :class:`~drivers.world.BeltPlant`.

    Parameters
    ----------
    config : Cia402BeltEmulatorConfig
        Bus, node id and units.
    plant : BeltPlant
        The belt the drive runs.
    """

    config: Cia402BeltEmulatorConfig
    plant_protocol = BeltPlant

    def __init__(self, config: Cia402BeltEmulatorConfig, plant: BeltPlant) -> None:
        super().__init__(config, plant)
        self._target_counts = 0
        self._travel_counts = 0.0
        self._last_tick = time.monotonic()

    def _halt_motion(self) -> None:
        self._plant.set_belt(False)

    def _speed_mm_s(self) -> float:
        return float(self._plant.belt_speed_mm_s())

    def _velocity_counts(self) -> int:
        return round(self._speed_mm_s() * self.config.counts_per_mm)

    def _position_counts(self) -> int:
        return round(self._travel_counts)

    def _apply_velocity(self) -> None:
        running = (self._state is S.OPERATION_ENABLED and self._mode == MODE_PV
                   and not self._controlword & CW_HALT and self._target_counts > 0
                   and not self._refuse_target)
        if running:
            self._plant.set_belt(True, self._target_counts / self.config.counts_per_mm)
        else:
            self._plant.set_belt(False)

    def _on_enabled(self) -> None:
        self._apply_velocity()

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        super()._on_write(index, subindex, od, data)
        if index in (0x60FF, 0x6060):
            with self._lock:
                if index == 0x60FF:
                    (self._target_counts,) = struct.unpack_from("<l", data)
                try:
                    self._apply_velocity()
                except Exception as exc:  # a plant error must not kill the bus thread
                    self._internal_fault(exc)

    def _operate(self, cw: int, previous: int) -> None:
        self._apply_velocity()

    def _update_motion(self) -> None:
        now = time.monotonic()
        speed_counts = self._speed_mm_s() * self.config.counts_per_mm
        self._travel_counts += speed_counts * (now - self._last_tick)
        self._last_tick = now
        self._bits &= ~(SW_TARGET_REACHED | SW_BIT12)
        if self._state is not S.OPERATION_ENABLED:
            return
        goal = 0 if (self._controlword & CW_HALT or self._mode != MODE_PV) else max(
            self._target_counts, 0)
        if abs(speed_counts - goal) <= max(1.0, 0.01 * abs(goal)):
            self._bits |= SW_TARGET_REACHED
        if abs(speed_counts) < 1.0:
            self._bits |= SW_BIT12
