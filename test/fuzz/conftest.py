"""
The hypothesis profile of the fuzz tests.

``fuzz`` (the default) is derandomised: every run, on CI and here, draws the same examples, so a
run never fails by chance; the example counts are set per test (``fuzz_helpers.examples``) to
keep the whole folder at about half a minute on the 2-core development CPU. For hunting locally,
``HYPOTHESIS_PROFILE=fuzz-random`` draws new examples each run and ``FUZZ_SCALE=10`` ten times as
many. A failure prints its reproduction blob (``@reproduce_failure``) either way.
"""

import os

from hypothesis import HealthCheck, settings

_COMMON = dict(
    deadline=None,
    print_blob=True,
    database=None,  # nothing written under the repository; derandomised runs need none
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.register_profile('fuzz', derandomize=True, **_COMMON)
settings.register_profile('fuzz-random', derandomize=False, **_COMMON)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'fuzz'))
