"""Fixtures shared by the test modules."""

import pytest
import torch


@pytest.fixture
def seed_one_thread():
    """Seed torch and run on one thread: tiny models gain nothing from threads, and on a
    shared 2-core machine two threads contending with another process make their steps ten
    times slower."""
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
