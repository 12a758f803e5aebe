"""``--device cuda``: where a GPU is present, both learners train on it and a run's checkpoint
resumes there (on a CPU-only machine the device is refused in one line: tests/unit/test_cli.py)."""

import pytest
import torch

from modbench.core.budget import Budget
from modbench.learn.agents import make_agent

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")

TINY = Budget(epochs=1, cycles=2, updates_per_cycle=3, test_episodes=2)


@pytest.mark.parametrize(("agent", "settings"), [("ddpg_her", {}), ("mddpg", {"transfer": "hard"})])
def test_agents_train_on_cuda_and_resume_there(tmp_path, agent, settings):
    kwargs = {"device": "cuda", "hidden": (32, 32), "batch_size": 32, **settings}
    full = make_agent(agent, **kwargs).train("modbench/ToyPush-v0", TINY, 0, checkpoint=tmp_path / "a")
    assert [p.epoch for p in full] == [0, 1] and full[-1].updates == 6
    first = Budget(epochs=0, cycles=2, updates_per_cycle=3, test_episodes=2)
    make_agent(agent, **kwargs).train("modbench/ToyPush-v0", first, 0, checkpoint=tmp_path / "b")
    resumed = make_agent(agent, **kwargs).train("modbench/ToyPush-v0", TINY, 0, checkpoint=tmp_path / "b")
    assert [p.env_steps for p in resumed] == [p.env_steps for p in full]
