"""The ``canopen`` fence backend: a CiA 402 servo drive over CAN.

Uses the :mod:`canopen` package (SDO client, NMT master, PDO maps, EMCY consumer,
heartbeat consumer) on a :mod:`python-can <can>` bus through
:class:`drivers.cia402.link.Cia402Link` (shared with the ``canopen`` belt): canopen's
calls block, so every one of them runs in :func:`asyncio.to_thread`; frames arriving
on python-can's notifier thread (TPDO, heartbeat, EMCY, error frames) are handed to
the event loop with ``loop.call_soon_threadsafe`` and wake whoever waits on the drive.

Bring-up (``open``), every step bounded by the open deadline:

1. connect the bus (``interface``/``channel``; ``virtual`` here, SocketCAN on a
   real cell), NMT PRE-OPERATIONAL;
2. check 0x1000 (CiA 402 device) and 0x6502 (profile position and homing);
3. set the heartbeat producer 0x1017 to ``heartbeat_period_s``;
4. map the PDOs over SDO: TPDO1 = statusword 0x6041 + position actual 0x6064 +
   mode display 0x6061 (event driven, event timer ``tpdo_period_s``, inhibit time
   ``tpdo_inhibit_s``);
   RPDO1 = controlword 0x6040 + mode 0x6060; RPDO2 = target 0x607A + profile
   velocity 0x6081; with ``stop_sensors`` TPDO2 = statusword 0x6041 + digital inputs
   0x60FD (TPDO1's 8 bytes are full; timed like TPDO1, so an eye's change arrives
   within one control-loop tick plus the inhibit time), otherwise TPDO2 off;
5. NMT OPERATIONAL; wait for the first TPDO and the first heartbeat.

Motion: power state machine with the controlword (shutdown 0x06, switch on 0x07,
enable operation 0x0F, disable voltage 0x00, quick stop 0x02, fault reset rising
bit 7), each transition confirmed by the statusword. ``move_to`` uses profile
position mode: RPDO2 target and velocity, then controlword bit 4 (new set-point)
with bit 5 (change set immediately); the drive acknowledges with statusword bit 12,
the backend clears bit 4 and waits for bit 10 (target reached). ``home`` runs
homing mode 6 with ``homing_method`` (0x6098) and ``home_velocity_dps`` (0x6099),
waiting for statusword bits 12 and 10 (bit 13: homing error).

Supervision, checked by every wait: an EMCY latches the typed
:class:`~drivers.errors.DriveFault` (:func:`~drivers.errors.drive_fault_from_emcy`);
statusword FAULT raises it; no heartbeat within ``heartbeat_timeout_s`` raises
:class:`~drivers.errors.HeartbeatLost`; a CAN error frame or a failed send raises
:class:`~drivers.errors.BusError`; a heartbeat reporting a state other than
OPERATIONAL (a drive that rebooted) raises :class:`~drivers.errors.DeviceNotReady`.
All of them stay latched until :meth:`~drivers.fence.FenceAxis.fault_reset` succeeds.

Stop sensors: :meth:`~drivers.fence.FenceAxis.wait_stop` waits on the TPDOs as they
arrive (no SDO polling); 0x60FD's bits are decoded by the base class.

Units: counts = degrees x ``counts_per_rev`` x ``gear_ratio`` / 360.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass

from drivers.cia402.drive import (
    CW_CHANGE_IMMEDIATELY,
    CW_HALT,
    CW_NEW_SETPOINT,
    MODE_HOMING,
    MODE_PP,
    SW_BIT12,
    SW_BIT13,
    SW_TARGET_REACHED,
    Command,
)
from drivers.cia402.link import CanopenLinkConfig, Cia402Backend, check_link_settings
from drivers.errors import DeviceNotReady, DriverError, IllegalState
from drivers.fence import DIGITAL_INPUTS, AxisState, FenceAxis, FenceAxisConfig, FenceStatus

__all__ = ["CanopenFenceAxis", "CanopenFenceConfig"]

#: 0x6502 bits: profile position (bit 0) and homing (bit 5).
_MODES_NEEDED = 0x21


@dataclass(frozen=True, slots=True)
class CanopenFenceConfig(FenceAxisConfig, CanopenLinkConfig):
    """The ``canopen`` fence backend.

    Attributes
    ----------
    The CANopen fields (interface, channel, bitrate, node_id, counts_per_rev, eds_path,
    TPDO, heartbeat and SDO timings) are :class:`~drivers.cia402.link.CanopenLinkConfig`'s.

    gear_ratio : float
        Motor revolutions per joint revolution.
    homing_method : int
        CiA 402 homing method (0x6098). The default 19 homes on the home switch (the
        emulator's ``home_switch_deg``); 35 makes the current position home.
    home_offset_deg : float
        Joint angle of the home position (written to 0x607C as the home offset): after
        homing the drive reports this angle at the home switch, so the joint frame
        matches the station's whatever angle the switch is mounted at.
    """

    channel: str = "celld-fence"
    gear_ratio: float = 10.0
    homing_method: int = 19
    home_offset_deg: float = 0.0

    def __post_init__(self) -> None:
        FenceAxisConfig.__post_init__(self)
        check_link_settings("fence", self)
        if not isinstance(self.gear_ratio, int | float) or not self.gear_ratio > 0:
            raise ValueError(f"fence config 'gear_ratio': expected > 0, got {self.gear_ratio!r}")
        if (
            isinstance(self.home_offset_deg, bool)
            or not isinstance(self.home_offset_deg, int | float)
            or not self.min_deg <= self.home_offset_deg <= self.max_deg
        ):
            raise ValueError(
                f"fence config 'home_offset_deg': expected a number in "
                f"[{self.min_deg:g}, {self.max_deg:g}], got {self.home_offset_deg!r}"
            )

    @property
    def counts_per_deg(self) -> float:
        """Encoder counts per joint degree."""
        return self.counts_per_rev * self.gear_ratio / 360.0


class CanopenFenceAxis(Cia402Backend, FenceAxis):
    """Fence axis on a CiA 402 drive over CANopen.

    Parameters
    ----------
    config : CanopenFenceConfig
        Bus, node, units, timing and limits.
    """

    backend = "canopen"
    config_type = CanopenFenceConfig
    config: CanopenFenceConfig

    def __init__(self, config: CanopenFenceConfig) -> None:
        super().__init__(config)
        inputs = (DIGITAL_INPUTS,) if config.stop_sensors is not None else ()
        self._link = self._make_link(config, feedback=(0x6064, 0x6061),
                                     setpoints=(0x607A, 0x6081), modes_mask=_MODES_NEEDED,
                                     inputs=inputs)

    def _closing(self) -> None:
        super()._closing()
        self._link.interrupt()  # a wait_stop waiting for the next TPDO ends now

    def _counts(self) -> int:
        return self._link.values.get(0x6064, 0)

    # -- lifecycle and power -----------------------------------------------------------

    # open / close: drivers.cia402.link.Cia402Backend

    async def _enable(self) -> None:
        await self._link.enable(MODE_PP)

    async def _disable(self) -> None:
        await self._link.disable()

    async def _quick_stop(self) -> None:
        await self._link.quick_stop()

    async def _fault_reset(self) -> None:
        restarts = self._link.restarts
        await self._link.fault_reset()
        if self._link.restarts != restarts:  # the drive was restarted: reference lost
            self._homed = False

    # -- motion ------------------------------------------------------------------------

    async def _home(self) -> None:
        cfg = self.config
        link = self._link
        link.require_enabled("home()")
        node = link.node()
        speed = max(1, round(cfg.home_velocity_dps * cfg.counts_per_deg))

        def write() -> None:
            node.sdo[0x6098].raw = cfg.homing_method
            node.sdo[0x6099][1].raw = speed
            node.sdo[0x6099][2].raw = speed
            node.sdo[0x607C].raw = round(cfg.home_offset_deg * cfg.counts_per_deg)

        await link.blocking("homing parameters", write)
        # Entering homing mode clears bits 12/13 in the drive, so the statusword that
        # shows mode 6 (waited for by set_mode) carries no stale "attained" or "error".
        if link.values.get(0x6061) == MODE_HOMING:
            await link.set_mode(MODE_PP)
        await link.set_mode(MODE_HOMING)
        try:
            await link.send_controlword(Command.ENABLE_OPERATION.value | CW_NEW_SETPOINT)
            sw = await link.wait(
                lambda sw: bool(sw & SW_BIT13) or (sw & (SW_BIT12 | SW_TARGET_REACHED))
                == (SW_BIT12 | SW_TARGET_REACHED),
                require_enabled=True, what="homing attained",
            )
            await link.send_controlword(Command.ENABLE_OPERATION.value)
            if sw & SW_BIT13:
                raise IllegalState(f"fence {cfg.name!r}: drive reports a homing error "
                                   f"(method {cfg.homing_method})")
        except BaseException:
            # Best effort, bounded: leave homing mode so the next homing starts clean.
            with contextlib.suppress(DriverError, TimeoutError):
                async with asyncio.timeout(0.3):
                    if link.state() == "OPERATION ENABLED":
                        await link.set_mode(MODE_PP)
            raise
        await link.set_mode(MODE_PP)

    async def _move_to(self, angle_deg: float, velocity_dps: float) -> None:
        cfg = self.config
        link = self._link
        link.require_enabled("move_to()")
        if link.values.get(0x6061) != MODE_PP:
            await link.set_mode(MODE_PP)
        target = round(angle_deg * cfg.counts_per_deg)
        velocity = max(1, round(velocity_dps * cfg.counts_per_deg))
        await link.send_setpoints({0x607A: target, 0x6081: velocity})
        run = Command.ENABLE_OPERATION.value | CW_CHANGE_IMMEDIATELY
        await link.send_controlword(run | CW_NEW_SETPOINT)
        await link.wait(lambda sw: bool(sw & SW_BIT12), require_enabled=True,
                        what="set-point acknowledge")
        await link.send_controlword(run)
        await link.wait(
            lambda sw: (sw & (SW_BIT12 | SW_TARGET_REACHED)) == SW_TARGET_REACHED,
            require_enabled=True, what="target reached",
        )

    async def _halt(self) -> None:
        link = self._link
        if link.state() != "OPERATION ENABLED":
            return
        try:
            link.node()
        except DeviceNotReady:  # not connected: nothing to halt
            return
        await link.send_controlword(Command.ENABLE_OPERATION.value | CW_HALT)

    async def _position_deg(self) -> float:
        await self._link.fresh_feedback()
        return self._counts() / self.config.counts_per_deg

    async def _status(self) -> FenceStatus:
        link = self._link
        await link.fresh_feedback()
        sw = link.statusword or 0
        state = AxisState(link.state())
        fault_code: int | None = None
        if link.fault is not None:
            fault_code = link.fault.code
        elif state in (AxisState.FAULT, AxisState.FAULT_REACTION_ACTIVE):
            fault_code = 0
        moving = state is AxisState.OPERATION_ENABLED and not sw & SW_TARGET_REACHED
        return FenceStatus(
            state=state,
            position_deg=self._counts() / self.config.counts_per_deg,
            homed=self._homed,
            moving=moving,
            fault_code=fault_code,
            timestamp_s=link.feedback_s,
        )

    # -- stop sensors: 0x60FD arrives in TPDO2 -----------------------------------------

    def _stop_inputs(self) -> tuple[int, float]:
        link = self._link
        return link.values.get(DIGITAL_INPUTS, 0), link.changed_s.get(DIGITAL_INPUTS, 0.0)

    async def _next_stop_inputs(self) -> None:
        await self._link.next_event()
