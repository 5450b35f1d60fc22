"""Shared fixtures: a real engine subprocess on free loopback ports, clients, small meshes."""

import numpy as np
import pytest

from tests.helpers import EngineProcess, grid


#: The modules that take longest (render workers, Dask clusters): the parallel run of
#: `make test` hands them out first, so it does not end with one worker still busy on one.
SLOWEST_FIRST = ("tests/render/", "tests/batch/", "tests/server/test_render_command.py",
                 "tests/server/test_write_safety.py")


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: not item.nodeid.startswith(SLOWEST_FIRST))   # stable: else as collected


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    """One engine per test module, with an empty workspace."""
    process = EngineProcess(tmp_path_factory.mktemp("workspace")).start()
    yield process
    process.stop()


@pytest.fixture
def client(engine):
    with engine.client() as c:
        yield c


@pytest.fixture
def grid_mesh(client, request):
    """A grid uploaded as a mesh named after the test, with handles 'left' (x=0) and 'right' (x=1)."""
    name = request.node.name[:40]
    V, F = grid()
    client.upload(name, V, F)
    client.set_handle(name, "left", np.flatnonzero(V[:, 0] < 1e-9))
    client.set_handle(name, "right", np.flatnonzero(V[:, 0] > 1 - 1e-9))
    return name, V, F

