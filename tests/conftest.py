"""Suite-wide test settings (owned by the lead; package conftests may add fixtures).

Hypothesis runs derandomized with a bounded example count so that the whole
suite is deterministic and stays inside CI's time budget on 2 cores; set
``HYPOTHESIS_PROFILE=thorough`` locally for a longer search.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "thorough",
    max_examples=2000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
