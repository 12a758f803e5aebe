"""The built-in tasks and agents. Importing their modules registers them (``register_task``,
``register_agent``); this module is what imports them, so that the registry imports neither."""

from __future__ import annotations

import importlib


def load_builtin_tasks() -> None:
    """Import the bundled adapters (``modbench.tasks``) so that they register themselves."""
    try:  # gymnasium-robotics prints a note about Adroit v1 rewards (not used here) at every import
        from farama_notifications import notifications

        notifications.pop("gymnasium_robotics", None)
    except ImportError:
        pass
    importlib.import_module("modbench.tasks")


def load_builtin_agents() -> None:
    """Import M-DDPG and ``modbench.baselines``, whose agents register themselves."""
    importlib.import_module("modbench.mddpg.agent")
    importlib.import_module("modbench.baselines")
