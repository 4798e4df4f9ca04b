"""Backends by name, created from their typed configs (or keywords the config checks)."""

from __future__ import annotations

import pytest
from driver_fakes import KinematicFence, ScriptedCurtain

from drivers.cia402.belt import CanopenBeltConfig
from drivers.cia402.emulator import Cia402BeltEmulatorConfig, Cia402EmulatorConfig
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
from drivers.curtain.serial_link import SerialCurtain
from drivers.registry import (
    BELT_BACKENDS,
    CURTAIN_BACKENDS,
    FENCE_BACKENDS,
    belt_backend,
    create_curtain,
    create_fence,
    curtain_backend,
    fence_backend,
)
from drivers.simdev import SimCurtain, SimFenceAxis


def test_every_registered_backend_loads_and_names_itself() -> None:
    """Each registry entry imports to a class whose ``backend`` is its registry name."""
    for name in FENCE_BACKENDS:
        assert fence_backend(name).backend == name
    for name in CURTAIN_BACKENDS:
        assert curtain_backend(name).backend == name
    for name in BELT_BACKENDS:
        assert belt_backend(name).backend == name


def test_unknown_backend_lists_the_known_ones() -> None:
    """An unknown backend name raises ValueError listing the valid names."""
    with pytest.raises(ValueError, match=r"unknown fence backend 'ethercat'.*canopen"):
        fence_backend("ethercat")


def test_create_takes_the_backends_typed_config_as_is() -> None:
    """A typed config reaches the backend unchanged (the daemon builds it from the
    validated station file; nothing is re-parsed here)."""
    cfg = CanopenFenceConfig(channel="st1", node_id=3, gear_ratio=50.0, max_deg=80.0)
    assert create_fence("canopen", cfg).config is cfg
    with pytest.raises(AttributeError):
        cfg.node_id = 4  # type: ignore[misc]


@pytest.mark.parametrize(("settings", "message"), [
    ({"chanel": "x"}, r"st\.toml \[fence_axis\]: .*'chanel'"),
    ({"node_id": 200}, r"st\.toml \[fence_axis\]: .*node_id"),
    ({"min_deg": 10, "max_deg": 0}, r"min_deg < max_deg"),
])
def test_keyword_settings_are_checked_by_the_config(settings: dict[str, object],
                                                    message: str) -> None:
    """Keywords build the backend's config, whose own checks name the key and the place."""
    with pytest.raises(ValueError, match=message):
        create_fence("canopen", settings, where="st.toml [fence_axis]")


def test_settings_of_another_type_are_refused() -> None:
    """Neither the backend's config nor its keywords: a TypeError naming the config."""
    with pytest.raises(TypeError, match="CanopenFenceConfig"):
        create_fence("canopen", ["channel", "c"])  # type: ignore[arg-type]


def test_create_passes_plants_only_to_sim_backends(tmp_path: object) -> None:
    """sim backends need a plant; device backends refuse one."""
    assert isinstance(create_fence("sim", {}, plant=KinematicFence()), SimFenceAxis)
    assert isinstance(create_fence("canopen", {"channel": "c"}), CanopenFenceAxis)
    assert isinstance(create_curtain("sim", {"beams": 8}, plant=ScriptedCurtain(8)), SimCurtain)
    assert isinstance(create_curtain("serial", {"port": "/dev/null"}), SerialCurtain)
    with pytest.raises(ValueError, match="needs a plant"):
        create_fence("sim", {})
    with pytest.raises(ValueError, match="emulator"):
        create_fence("canopen", {}, plant=KinematicFence())


def test_emulator_config_matches_the_axis() -> None:
    """Cia402EmulatorConfig.matching copies bus, node and units from the axis config."""
    axis = CanopenFenceConfig(channel="st9", node_id=7, counts_per_rev=1000, gear_ratio=3.0)
    emu = Cia402EmulatorConfig.matching(axis, home_switch_deg=5.0)
    assert (emu.channel, emu.node_id, emu.counts_per_rev, emu.gear_ratio) == ("st9", 7, 1000, 3.0)
    assert emu.counts_per_deg == pytest.approx(axis.counts_per_deg)
    assert emu.home_switch_deg == 5.0


def test_belt_emulator_config_matches_the_belt() -> None:
    """Cia402BeltEmulatorConfig.for_belt copies bus, node and units from the belt config."""
    belt = CanopenBeltConfig(channel="b1", node_id=4, counts_per_rev=2000, mm_per_rev=62.5)
    emu = Cia402BeltEmulatorConfig.for_belt(belt)
    assert (emu.channel, emu.node_id, emu.counts_per_mm) == ("b1", 4, belt.counts_per_mm)
