"""Small refusals: `repo rm` of a folder that is not an entry, `repo ls` with a bad entry, a full
disk (files and the results lock), and a kept policy copied from another run (README, "Bad input")."""

import errno
import json
import os
import shutil

import numpy as np
import pytest

from modbench.cli import main
from modbench.core import files
from modbench.core.errors import ModbenchError
from modbench.core.features import ACTION_DIM
from modbench.core.modules import Composer
from modbench.core.registry import task_spec
from modbench.experiments import filmstrip
from modbench.experiments.filmstrip import _Unrenderable, filmstrips, policy_run_problem, run_key
from modbench.experiments.lock import LOCK_FILE, locked_results
from modbench.experiments.store import POLICY_FILE, write_finished_run
from modbench.learn.checkpoint import RUN_FILE
from modbench.learn.ddpg import DDPGConfig, Policy
from modbench.learn.policies import load_policy, save_policy
from modbench.mddpg.repository import DESCRIPTOR, ModuleDescriptor, ModuleRepository

TASK = "modbench/ToyReach-v0"


def _descriptor(seed: int = 0) -> ModuleDescriptor:
    return ModuleDescriptor(
        task=TASK, module="reach", skill="reach", simulator="toy", robot="toy", features=("ee_pos",),
        achieved="ee_pos", subgoal="goal", obs_dim=3, goal_dim=3, action_dim=4, hidden=(8,), seed=seed,
        budget={}, env_steps=0, final_success=0.5, code_version={},
    )  # fmt: skip


# --- repo rm / repo ls -----------------------------------------------------------------------------


def test_repo_rm_refuses_a_folder_that_is_not_a_module_entry(tmp_path, capsys):
    (tmp_path / "stray").mkdir()
    assert main(["repo", "rm", "stray", "--repo", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "not a module entry" in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / "stray").is_dir()  # left where it was


def test_repo_ls_lists_the_good_entries_and_one_line_per_bad_one_exit_2(tmp_path, capsys):
    repo = ModuleRepository(tmp_path)
    good = repo.save(_descriptor(), {"actor.w": np.zeros(2, np.float32)})
    for name in ("broken-a", "broken-b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / DESCRIPTOR).write_text("{not json\n\n")
    assert main(["repo", "ls", "--repo", str(tmp_path)]) == 2  # a malformed entry is bad input
    out, err = capsys.readouterr()
    assert "1 module(s)" in out and good.id in out
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "broken-a" in lines[0] and "broken-b" in lines[1]


# --- a full disk -----------------------------------------------------------------------------------


def _full_disk(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class _FullHandle:
    """What ``os.fdopen`` gives on a full disk: writes fail with ENOSPC."""

    def __init__(self, fd, *_args, **_kwargs):
        os.close(fd)

    def __enter__(self):
        return self

    def __exit__(self, *_exc):
        return False

    write = flush = staticmethod(_full_disk)


@pytest.mark.parametrize("where", ["write", "fsync"])
@pytest.mark.parametrize(
    "write",
    [
        lambda path: files.atomic_write_text(path, "new\n"),
        lambda path: files.write_json(path, {"new": 1}),
        lambda path: files.atomic_write_bytes(path, b"new\n"),
    ],
    ids=["text", "json", "bytes"],
)
def test_a_full_disk_names_the_file_and_keeps_the_previous_version(tmp_path, monkeypatch, where, write):
    path = tmp_path / "out.json"
    path.write_text("old\n")
    if where == "write":
        monkeypatch.setattr(files.os, "fdopen", _FullHandle)
    else:
        monkeypatch.setattr(files.os, "fsync", _full_disk)
    with pytest.raises(ModbenchError) as caught:
        write(path)
    assert str(caught.value) == f"cannot write {path}: no space left on device"
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]  # no temporary file left


def test_a_full_disk_leaves_no_empty_lock_file(tmp_path, monkeypatch):
    folder = tmp_path / "results"
    monkeypatch.setattr(os, "pwrite", _full_disk)
    with pytest.raises(ModbenchError) as caught, locked_results(folder):
        pass
    message = str(caught.value)
    assert str(folder) in message and "no space left on device" in message
    assert len(message.splitlines()) == 1
    assert not (folder / LOCK_FILE).exists()
    monkeypatch.undo()
    with locked_results(folder) as lock:  # nothing in the way once there is room again
        assert json.loads(lock.read_text())["pid"] == os.getpid()


# --- a kept policy records its run -----------------------------------------------------------------


def _save(path, run=None):
    spec = task_spec(TASK)
    policies = [
        Policy(view.obs_dim, view.goal_dim, ACTION_DIM, DDPGConfig(hidden=(8,)), "cpu")
        for view in Composer(spec).views
    ]
    save_policy(path, spec, "modules", policies, run)
    return spec


def _run_folder(root, arm):
    config = {"scenario": "toy", "arm": arm, "agent": "mddpg", "task": TASK, "seed": 0,
              "budget": {"epochs": 1}, "settings": {}}  # fmt: skip
    run_dir = root / run_key(config)
    run_dir.mkdir(parents=True)
    rows = [{"epoch": e, "env_steps": 100 * e, "updates": 0, "wall_s": 0.0, "success_rate": 0.0,
             "mean_return": 0.0} for e in (0, 1)]  # fmt: skip
    write_finished_run(run_dir, config, {}, rows, {})  # a finished run (its curve: 2 evaluations)
    return run_dir, config


def test_a_kept_policy_records_the_run_its_checkpoint_belongs_to(tmp_path):
    checkpoint = tmp_path / "checkpoint"
    checkpoint.mkdir()
    (checkpoint / RUN_FILE).write_text(json.dumps({"key": "toy.a.seed0.0123456789", "config": {}}))
    spec = _save(checkpoint / POLICY_FILE)
    assert load_policy(checkpoint / POLICY_FILE, spec).run == "toy.a.seed0.0123456789"
    spec = _save(tmp_path / POLICY_FILE)  # no record of a run: none kept (as in older files)
    assert load_policy(tmp_path / POLICY_FILE, spec).run is None


def test_the_filmstrip_refuses_a_policy_of_another_run_and_accepts_older_ones(tmp_path):
    mine, config = _run_folder(tmp_path, "a")
    other, _ = _run_folder(tmp_path, "b")
    assert policy_run_problem(mine, config, mine.name) == ""
    assert "not checked" in policy_run_problem(mine, config, None)
    with pytest.raises(_Unrenderable, match="not of this run"):
        policy_run_problem(mine, config, other.name)


def test_a_policy_copied_from_another_arm_gets_a_note_not_a_filmstrip(tmp_path, monkeypatch):
    mine, _ = _run_folder(tmp_path, "a")
    other, _ = _run_folder(tmp_path, "b")
    _save(other / POLICY_FILE, run=other.name)
    shutil.copyfile(other / POLICY_FILE, mine / POLICY_FILE)
    monkeypatch.setattr(filmstrip, "GL_BACKENDS", ("egl",))
    strip = filmstrips([mine])[mine]
    assert strip.image is None
    assert "not of this run" in strip.note and other.name in strip.note
