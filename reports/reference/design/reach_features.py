"""Which features should a reach module observe? A measurement, run with:

    .venv/bin/python reports/reference/design/reach_features.py > reports/reference/design/reach_features.txt

Trains a FetchReach reach module with M-DDPG (5 epochs of 10 cycles, seed 0) twice: observing the
end-effector only (ee_pos, ee_velp: modbench's choice) and observing the fingers too
(+ gripper_state, gripper_vel). Each is then copied into the reach_object module of Push
(fingers blocked, like Reach) and PickAndPlace (fingers free) and evaluated before any update
(epoch 0, 50 test episodes, 3 seeds): the module succeeds when it hands over, i.e. the gripper
comes within 0.05 m of the object.
"""

import dataclasses
import tempfile

import numpy as np
import torch

import modbench.tasks  # noqa: F401
from modbench.learn.agents import Budget, make_agent
from modbench.core.registry import load_builtin_agents, register_task, task_spec

ARM = ("ee_pos", "gripper_state", "ee_velp", "gripper_vel")


def variant(task_id: str, features: tuple[str, ...], tag: str) -> str:
    base = task_spec(task_id)
    modules = (dataclasses.replace(base.modules[0], features=features), *base.modules[1:])
    spec = dataclasses.replace(base, id=task_id.replace("modbench/", f"modbench-{tag}/"), modules=modules)
    name = {"Reach": "reach", "Push": "push", "PickAndPlace": "pick_and_place"}[task_id.split("Fetch")[1][:-3]]
    register_task(spec, "modbench.tasks.fetch:FetchTask", {"task": name, "spec": spec})
    return spec.id


def main() -> None:
    torch.set_num_threads(1)
    load_builtin_agents()
    for tag, features in (("ee", ("ee_pos", "ee_velp")), ("fingers", ARM)):
        reach, push, pnp = (variant(f"modbench/Fetch{t}-v0", features, tag) for t in ("Reach", "Push", "PickAndPlace"))
        with tempfile.TemporaryDirectory() as repo:
            source = make_agent("mddpg", transfer="none", save_to=repo)
            curve = source.train(reach, Budget(epochs=5, cycles=10), seed=0)
            print(f"[{tag}] reach module observes {'+'.join(features)}: FetchReach success {curve[-1].success_rate:.2f}")
            for target in (push, pnp):
                rates = []
                for seed in (0, 1, 2):
                    agent = make_agent("mddpg", transfer="none", repo=repo, sources={"reach_object": f"{reach}:reach"})
                    rates.append(agent.train(target, Budget(epochs=0, test_episodes=50), seed)[0].module_success["reach_object"])
                print(f"[{tag}]   -> {target}: epoch-0 reach_object success {np.round(rates, 2).tolist()}, mean {np.mean(rates):.2f}")


if __name__ == "__main__":
    main()
