import os

# Tests run on the CPU, single-threaded XLA where it matters for determinism.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# No persistent compilation cache in tests: nothing written under ~/.cache, and every
# compile-count test sees real compiles (tests/test_xla_cache.py tests the cache itself).
os.environ.setdefault("EVOJAX_SWARM_CACHE", "0")

import pytest  # noqa: E402

from evojax_swarm import STRATEGIES  # noqa: E402

STRATEGY_NAMES = sorted(STRATEGIES)


@pytest.fixture(params=STRATEGY_NAMES)
def strategy_name(request):
    return request.param
