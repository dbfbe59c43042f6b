import os

# Tests run on the CPU, single-threaded XLA where it matters for determinism.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

from evojax_swarm import STRATEGIES  # noqa: E402

STRATEGY_NAMES = sorted(STRATEGIES)


@pytest.fixture(params=STRATEGY_NAMES)
def strategy_name(request):
    return request.param
