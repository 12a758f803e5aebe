"""The shipped module repository and the thesis' jumpstart on Fetch."""

import subprocess
import sys

import pytest

from modbench.core.budget import Budget
from modbench.learn.agents import make_agent
from modbench.mddpg.repository import SHIPPED, ModuleRepository

SOURCES = {
    "modbench/ToyReach-v0:reach",
    "modbench/FetchReach-v0:reach",
    "modbench/FetchPush-v0:reach_object",
    "modbench/FetchPush-v0:push",
    "modbench/FetchPickAndPlace-v0:reach_object",
    "modbench/FetchPickAndPlace-v0:carry",
    "modbench/MetaWorldReach-v0:reach",  # the other simulators' reach modules: cross-simulator sources
    "modbench/RobosuiteReach-v0:reach",
}


def test_shipped_repository_holds_the_source_tasks_modules():
    descriptors = ModuleRepository(SHIPPED).descriptors()
    assert {d.ref for d in descriptors} == SOURCES
    for d in descriptors:
        ModuleRepository(SHIPPED).load(d.id)  # every sha256 checks out
        if d.skill == "reach" and d.simulator in ("gymnasium-robotics", "metaworld", "robosuite"):
            assert d.final_success >= 0.9, d.id


def test_repo_ls_and_similarity_on_the_shipped_repository():
    ls = subprocess.run([sys.executable, "-m", "modbench", "repo", "ls"], capture_output=True, text=True)
    assert ls.returncode == 0 and f"{len(SOURCES)} module(s)" in ls.stdout
    assert "MetaWorldReach-v0" in ls.stdout and "RobosuiteReach-v0" in ls.stdout
    sim = subprocess.run(
        [sys.executable, "-m", "modbench", "similarity", "modbench/FetchPush-v0"],
        capture_output=True,
        text=True,
    )
    assert sim.returncode == 0
    reach_part = sim.stdout.split("module 'push'")[0]
    ranked = [line.split()[1] for line in reach_part.splitlines() if line[:1].isdigit()]
    assert set(ranked[:2]) == {"FetchReach-v0.reach.seed0", "FetchPickAndPlace-v0.reach_object.seed0"}


def _epoch0_reach_success(settings, seed):
    agent = make_agent("mddpg", **settings)
    curve = agent.train("modbench/FetchPush-v0", Budget(epochs=0, test_episodes=20), seed=seed)
    return curve[0].module_success["reach_object"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jumpstart_reach_module_copied_from_fetch_reach(seed):
    transferred = _epoch0_reach_success(
        {"transfer": "none", "sources": {"reach_object": "modbench/FetchReach-v0:reach"}}, seed
    )
    scratch = _epoch0_reach_success({"transfer": "none"}, seed)
    assert transferred >= 0.8
    assert scratch <= 0.2
