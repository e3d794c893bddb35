"""Shared pytest set-up: hypothesis profiles.

Profiles (select with ``HYPOTHESIS_PROFILE``): ``dev`` (default, fast),
``ci`` (derandomised so CI is reproducible, more examples) and ``nightly``
(many examples, for a long scheduled run).
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile("dev", max_examples=40, deadline=None)
settings.register_profile(
    "ci",
    max_examples=60,
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "nightly", max_examples=2000, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
