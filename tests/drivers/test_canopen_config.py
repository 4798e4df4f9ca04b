"""The canopen fence backend's configuration checks."""

from __future__ import annotations

import pytest

from drivers.cia402.fence import CanopenFenceConfig


@pytest.mark.parametrize("offset", [-120.0, 95.0, True, "0"])
def test_home_offset_outside_the_soft_limits_is_refused(offset) -> None:
    """A home offset the axis could never reach (or not a number) names the key."""
    with pytest.raises(ValueError, match="home_offset_deg"):
        CanopenFenceConfig(home_offset_deg=offset)


def test_home_offset_inside_the_limits_is_kept() -> None:
    """A valid home offset is stored as given."""
    assert CanopenFenceConfig(home_offset_deg=12.5).home_offset_deg == 12.5
