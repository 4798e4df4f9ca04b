"""The ``canopen`` belt backend: a CiA 402 drive in profile velocity mode.

The belt motor's drive is supervised exactly like the fence drive (same
:class:`~drivers.cia402.link.Cia402Link`: heartbeat, EMCY, bus errors, NMT), with
TPDO1 = statusword + velocity actual 0x606C + mode display 0x6061 and RPDO2 =
target velocity 0x60FF.

- ``start(speed)``: 0x60FF = speed in counts/s, then enable in profile velocity mode
  (0x6060 = 3) if needed; returns when the statusword reports the velocity reached
  (bit 10);
- ``set_speed`` on a running belt: a new 0x60FF, same wait;
- ``stop()``: 0x60FF = 0 and wait for speed zero (bit 12); the drive stays enabled,
  holding the belt;
- ``fault_reset()``: the CiA 402 fault reset; the belt ends stopped and disabled.

Units: counts = mm x ``counts_per_rev`` / ``mm_per_rev`` (belt travel per motor
revolution, gearbox and roller included).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from drivers.belt import BeltConfig, BeltDrive, BeltStatus
from drivers.cia402.drive import MODE_PV, SW_BIT12, SW_TARGET_REACHED
from drivers.cia402.link import CanopenLinkConfig, Cia402Backend, check_link_settings

__all__ = ["CanopenBelt", "CanopenBeltConfig"]

#: 0x6502 bit: profile velocity (bit 2).
_MODES_NEEDED = 0x04


@dataclass(frozen=True, slots=True)
class CanopenBeltConfig(BeltConfig, CanopenLinkConfig):
    """The ``canopen`` belt backend.

    Attributes
    ----------
    The CANopen fields (interface, channel, bitrate, node_id, counts_per_rev, eds_path,
    TPDO, heartbeat and SDO timings) are :class:`~drivers.cia402.link.CanopenLinkConfig`'s.

    mm_per_rev : float
        Belt travel per motor revolution, mm.
    """

    channel: str = "celld-belt"
    node_id: int = 2
    mm_per_rev: float = 100.0

    def __post_init__(self) -> None:
        BeltConfig.__post_init__(self)
        check_link_settings("belt", self)
        if not isinstance(self.mm_per_rev, int | float) or not self.mm_per_rev > 0:
            raise ValueError(f"belt config 'mm_per_rev': expected > 0, got {self.mm_per_rev!r}")

    @property
    def counts_per_mm(self) -> float:
        """Encoder counts per mm of belt travel."""
        return self.counts_per_rev / self.mm_per_rev


class CanopenBelt(Cia402Backend, BeltDrive):
    """Belt on a CiA 402 drive in profile velocity mode.

    Parameters
    ----------
    config : CanopenBeltConfig
        Bus, node, units, timing and limits.
    """

    backend = "canopen"
    config_type = CanopenBeltConfig
    config: CanopenBeltConfig

    def __init__(self, config: CanopenBeltConfig) -> None:
        super().__init__(config)
        self._link = self._make_link(config, feedback=(0x606C, 0x6061), setpoints=(0x60FF,),
                                     modes_mask=_MODES_NEEDED)
        self._target_counts = 0

    async def _open(self) -> None:
        await super()._open()
        self._target_counts = 0

    async def _start(self, speed_mm_s: float) -> None:
        link = self._link
        link.raise_latched()
        counts = max(1, round(speed_mm_s * self.config.counts_per_mm))
        self._target_counts = counts
        await link.send_setpoints({0x60FF: counts})
        if link.state() != "OPERATION ENABLED" or link.values.get(0x6061) != MODE_PV:
            await link.enable(MODE_PV)
        sent_after = link.feedback_count
        await link.wait(
            lambda sw: link.feedback_count > sent_after and bool(sw & SW_TARGET_REACHED)
            and abs(link.values.get(0x606C, 0) - counts) <= max(1, 0.02 * counts),
            require_enabled=True, what=f"belt speed {speed_mm_s} mm/s",
        )

    async def _stop(self) -> None:
        link = self._link
        link.raise_latched(allow_fault=True)
        self._target_counts = 0
        await link.send_setpoints({0x60FF: 0})
        if link.state() != "OPERATION ENABLED":
            return
        sent_after = link.feedback_count
        await link.wait(lambda sw: link.feedback_count > sent_after and bool(sw & SW_BIT12),
                        allow_fault=True, what="belt stopped")

    async def _fault_reset(self) -> None:
        self._target_counts = 0
        await self._link.send_setpoints({0x60FF: 0})
        await self._link.fault_reset()

    async def _status(self) -> BeltStatus:
        link = self._link
        await link.fresh_feedback()
        link.raise_latched()
        running = link.state() == "OPERATION ENABLED" and self._target_counts > 0
        return BeltStatus(
            running=running,
            set_speed_mm_s=self._set_speed_mm_s,
            actual_speed_mm_s=link.values.get(0x606C, 0) / self.config.counts_per_mm,
            timestamp_s=link.feedback_s or time.monotonic(),
        )
