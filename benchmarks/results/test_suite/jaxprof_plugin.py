"""pytest plugin: per test, process CPU time, wall time and the jax.monitoring durations
(trace, lowering, backend compile), one JSON line per test into $JAXPROF_DIR/<worker>.jsonl."""
import json, os, time, collections
import pytest
import jax.monitoring as mon

_acc = collections.Counter()

def _listener(event, duration, **kw):
    _acc[event] += duration

mon.register_event_duration_secs_listener(_listener)

@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _acc.clear()
    t, c = time.time(), time.process_time()
    yield
    row = {"test": item.nodeid, "wall": time.time() - t, "cpu": time.process_time() - c}
    row.update({k.split("/")[-1]: round(v, 3) for k, v in _acc.items()})
    folder = os.environ.get("JAXPROF_DIR", "/tmp/jaxprof")
    os.makedirs(folder, exist_ok=True)
    with open(f"{folder}/{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.jsonl", "a") as f:
        f.write(json.dumps(row) + "\n")
