"""Test configuration: hypothesis profiles, so that randomised tests are reproducible.

Both profiles are derandomised (the examples depend on the test only, never on the clock or on a
database of earlier failures), so ``make test`` draws the same examples on every run and every machine:

- ``ci`` (loaded when the environment variable ``CI`` is set): derandomised, no example database, no
  deadline (the machines of a CI service are shared and slow);
- ``dev`` (default): the same, so that a failure seen in CI is seen locally too.

``HYPOTHESIS_PROFILE`` selects a profile explicitly.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, deadline=None, max_examples=100, print_blob=True)
settings.register_profile("dev", derandomize=True, database=None, deadline=None, max_examples=100)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))
