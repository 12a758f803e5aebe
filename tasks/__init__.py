"""Task adapters, installed as ``modbench.tasks``; importing it registers every task.

``import modbench.tasks`` then ``gymnasium.make("modbench/FetchPush-v0")``. Simulator packages
are imported only when a task is made, so listing tasks needs no simulator.
"""

from modbench.core.registry import register_task
from modbench.tasks.fetch import FETCH_TASKS
from modbench.tasks.toy import TOY_TASKS

for _name, _spec in TOY_TASKS.items():
    register_task(_spec, "modbench.tasks.toy:ToyTask", {"task": _name})
for _name, _spec in FETCH_TASKS.items():
    register_task(_spec, "modbench.tasks.fetch:FetchTask", {"task": _name})

from modbench.tasks.metaworld_tasks import METAWORLD_TASKS  # noqa: E402

for _name, _spec in METAWORLD_TASKS.items():
    register_task(_spec, "modbench.tasks.metaworld_tasks:MetaWorldTask", {"task": _name})

from modbench.tasks.robosuite_tasks import ROBOSUITE_TASKS  # noqa: E402

for _name, _spec in ROBOSUITE_TASKS.items():
    register_task(_spec, "modbench.tasks.robosuite_tasks:RobosuiteTask", {"task": _name})
