import os

import pytest

# Rerun prints a first-run analytics banner otherwise; tests must not talk to the network.
os.environ.setdefault("RERUN_ANALYTICS", "0")

DATA = os.path.join(os.path.dirname(__file__), "data")


@pytest.fixture
def data_dir():
    return DATA
