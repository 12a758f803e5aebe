import fcntl
import pathlib

import pytest

import modbench.tasks  # noqa: F401  (registers every task)
from modbench.experiments.builtins import load_builtin_agents

load_builtin_agents()

SIM_DIR = pathlib.Path(__file__).parent / "sim"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if SIM_DIR in pathlib.Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.sim)


@pytest.fixture
def ray_alone(tmp_path_factory: pytest.TempPathFactory):
    """One local Ray instance at a time: a Ray test on another test worker (``make test`` runs
    pytest-xdist workers) waits for this one's to end."""
    lock = tmp_path_factory.getbasetemp().parent / "ray.lock"
    with open(lock, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield
