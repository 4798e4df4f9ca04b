"""Contract suite for :class:`drivers.curtain.LightCurtain`, run against every backend.

``serial`` reads the framed protocol from the firmware emulator over a real pty;
``sim`` samples the plant directly. Expected masks are set on the plant by the test.
"""

from __future__ import annotations

import asyncio

import pytest
from conftest import CurtainRig

from drivers.errors import DeviceNotReady, ImplausibleMask

pytestmark = pytest.mark.timeout(10)


@pytest.mark.parametrize("blocked", [0, 1, 5, 24])
async def test_read_returns_the_plant_mask(curtain_rig: CurtainRig, blocked: int) -> None:
    """read() returns the run of blocked beams the plant shows, with its count."""
    mask = (1 << blocked) - 1
    curtain_rig.plant.set_mask(mask)
    await asyncio.sleep(0.02)
    reading = await curtain_rig.curtain.read()
    assert reading.mask == mask
    assert reading.count == blocked
    assert reading.beams == 24
    assert reading.blocked == tuple(range(blocked))


async def test_readings_are_fresh_and_sequenced(curtain_rig: CurtainRig) -> None:
    """Each read() is a newer scan: sequence numbers and timestamps increase."""
    curtain = curtain_rig.curtain
    loop = asyncio.get_running_loop()
    called = loop.time()
    first = await curtain.read()
    second = await curtain.read()
    third = await curtain.read()
    assert first.timestamp_s >= called
    assert first.timestamp_s < second.timestamp_s < third.timestamp_s
    assert ((second.seq - first.seq) & 0xFFFF) >= 1
    assert ((third.seq - second.seq) & 0xFFFF) >= 1


async def test_a_change_is_seen_by_the_next_reads(curtain_rig: CurtainRig) -> None:
    """A new shadow shows up within a couple of scans."""
    curtain_rig.plant.set_mask(0b111)
    await curtain_rig.curtain.read()
    curtain_rig.plant.set_mask(0b1111111)
    masks = [(await curtain_rig.curtain.read()).mask for _ in range(4)]
    assert masks[-1] == 0b1111111


@pytest.mark.parametrize(("mask", "where"), [(0b1101, "gap at beams 1..1"),
                                             (0b11100, "beam 0"),
                                             (0b100000000001, "gap at beams 1..10")])
async def test_implausible_mask_is_refused_with_the_reading(
    curtain_rig: CurtainRig, mask: int, where: str
) -> None:
    """A gap inside the blocked beams (or a clear beam 0) raises ImplausibleMask."""
    curtain_rig.plant.set_mask(mask)
    await asyncio.sleep(0.02)
    with pytest.raises(ImplausibleMask, match=where) as caught:
        await curtain_rig.curtain.read()
    assert caught.value.reading.mask == mask
    curtain_rig.plant.set_mask(0b11)
    await asyncio.sleep(0.02)
    assert (await curtain_rig.curtain.read()).mask == 0b11


async def test_concurrent_reads_share_the_next_scan(curtain_rig: CurtainRig) -> None:
    """Several readers waiting together all get a scan; none hangs."""
    readings = await asyncio.gather(*(curtain_rig.curtain.read() for _ in range(5)))
    assert len(readings) == 5
    assert all(r.beams == 24 for r in readings)


async def test_closed_curtain_refuses_reads(curtain_rig: CurtainRig) -> None:
    """After aclose() (idempotent) read() raises DeviceNotReady."""
    await curtain_rig.curtain.aclose()
    await curtain_rig.curtain.aclose()
    with pytest.raises(DeviceNotReady):
        await curtain_rig.curtain.read()
