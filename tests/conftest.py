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
