import os

import pytest
import torch

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True)
def _seed_and_threads():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    yield


def pytest_collection_modifyitems(config, items):
    """The slow tests first (in file order), then the rest: spread over the workers longest first,
    the suite does not end waiting on one worker's last learning run."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
