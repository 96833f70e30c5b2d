import os

import pytest
import script_server
import torch

os.environ.setdefault("MPLBACKEND", "Agg")
script_server.warm_start_method()


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray (2 CPUs) per test worker, shared by every Ray test: each start costs seconds."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield ray
    ray.shutdown()


@pytest.fixture(autouse=True)
def _seed_and_threads():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    yield


def pytest_collection_modifyitems(config, items):
    """The tests on the local Ray first, then the other slow tests (in file order), then the rest:
    spread over the workers longest first, the suite does not end waiting on one worker's last
    learning run, and the Ray tests start in one worker's share (pytest-xdist's worksteal hands each
    worker a contiguous share), which then starts Ray once, not once per worker."""
    items.sort(
        key=lambda item: (
            "local_ray" not in getattr(item, "fixturenames", ()),
            item.get_closest_marker("slow") is None,
        )
    )
