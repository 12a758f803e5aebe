"""A run's identity covers the content of the files its settings name (README: "Matrices, the
results store and resume"; ``modbench.experiments.matrix``): a decomposition file named in a
matrix is found beside the file that names it, from whatever folder the matrix runs, its sha256 is
part of the run key (editing it makes new runs), the key holds the name as written and never the
path it was found at, and runs that name no file keep the keys they always had."""

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from modbench.cli import main
from modbench.core.budget import Budget
from modbench.core.errors import ModbenchError
from modbench.experiments.matrix import load_matrix, train_spec
from modbench.experiments.runner import plan, run_matrix
from modbench.learn.agents import make_agent
from modbench.mddpg.similarity import SCORING_VERSION

REPO = Path(__file__).resolve().parents[2]

DECOMPOSITION = (Path(__file__).parent / "data" / "near.toml").read_text(encoding="utf-8")

BUDGET = """seeds = [0]

[budget]
epochs = 1
cycles = 1
updates_per_cycle = 2
test_episodes = 2
"""

# {decomposition} is the arm's setting, as TOML
SCENARIO = """
[scenario.toy-own]
description = "ToyPush, M-DDPG from scratch in a decomposition of one's own"
target = "modbench/ToyPush-v0"

[[scenario.toy-own.arm]]
name = "mddpg-scratch"
agent = "mddpg"
settings = {{ transfer = "none", decomposition = {decomposition} }}
"""


def _study(folder: Path, decomposition: str = '"d.toml:near"', extra: str = "") -> Path:
    """Folder ``folder`` holding the matrix ``m.toml`` (one arm, its ``decomposition`` setting
    as TOML) and the decomposition file ``d.toml`` beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "d.toml").write_text(DECOMPOSITION)
    matrix = folder / "m.toml"
    matrix.write_text('name = "identity"\n' + BUDGET + extra + SCENARIO.format(decomposition=decomposition))
    return matrix


def _statuses(matrix: Path, results: Path) -> dict[str, str]:
    return {p.spec.key: p.status for p in plan(load_matrix(str(matrix)), results)}


def test_a_decomposition_file_is_found_beside_the_matrix_from_another_folder(tmp_path, monkeypatch, capsys):
    matrix = _study(tmp_path / "A")
    (tmp_path / "B").mkdir()
    monkeypatch.chdir(tmp_path / "B")  # no d.toml here
    assert main(["run", str(matrix), "--results", "res", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "0 finished, 1 to do" in out
    assert f'"decomposition": "{tmp_path / "A" / "d.toml"}:near"' in out  # what the run is given
    (spec,) = load_matrix("../A/m.toml").runs()
    assert spec.settings["decomposition"] == "d.toml:near"  # the key's config: the name as written
    assert spec.run_settings["decomposition"] == f"{tmp_path / 'A' / 'd.toml'}:near"
    digest = hashlib.sha256((tmp_path / "A" / "d.toml").read_bytes()).hexdigest()
    assert spec.config()["files"] == {"decomposition": digest}
    assert str(tmp_path) not in json.dumps(spec.config())  # the key does not depend on where it lives


def test_the_key_does_not_depend_on_where_the_matrix_lives(tmp_path):
    keys = [spec.key for spec in load_matrix(str(_study(tmp_path / "here"))).runs()]
    shutil.copytree(tmp_path / "here", tmp_path / "elsewhere" / "deeper")
    moved = [spec.key for spec in load_matrix(str(tmp_path / "elsewhere" / "deeper" / "m.toml")).runs()]
    assert moved == keys


def test_editing_the_decomposition_file_makes_its_runs_pending(tmp_path, monkeypatch):
    """A finished run, then edits of ``d.toml``: a threshold, then a comment only (the key hashes
    the file's bytes, so a comment counts too); its first content again finds the run finished."""
    matrix = _study(tmp_path / "A", extra="[settings]\nhidden = [16, 16]\nbatch_size = 16\n")
    (tmp_path / "B").mkdir()
    monkeypatch.chdir(tmp_path / "B")
    results = tmp_path / "B" / "res"
    report = run_matrix(load_matrix(str(matrix)), results, workers=1)  # trained with cwd B
    assert len(report.finished) == 1 and not report.failed, report.failed
    (key,) = report.finished
    recorded = json.loads((results / key / "config.json").read_text())
    assert recorded["settings"]["decomposition"] == "d.toml:near" and "decomposition" in recorded["files"]
    info = json.loads((results / key / "run_info.json").read_text())
    assert info["decomposition"] == f"{tmp_path / 'A' / 'd.toml'}:near"  # the file it trained with
    assert [t["module"] for t in info["transfer"]] == ["approach", "shove"]  # d.toml's modules
    assert _statuses(matrix, results) == {key: "finished"}

    decomposition = tmp_path / "A" / "d.toml"
    decomposition.write_text(DECOMPOSITION.replace("handover_threshold = 0.02", "handover_threshold = 0.03"))
    ((edited, status),) = _statuses(matrix, results).items()
    assert edited != key and status == "to run"
    decomposition.write_text(DECOMPOSITION.replace("# a decomposition", "# the decomposition"))
    ((commented, status),) = _statuses(matrix, results).items()
    assert commented not in (key, edited) and status == "to run"
    decomposition.write_text(DECOMPOSITION)
    assert _statuses(matrix, results) == {key: "finished"}


def test_a_run_refuses_a_file_edited_after_its_key_was_made(tmp_path):
    (spec,) = load_matrix(str(_study(tmp_path))).runs()
    spec.refuse_changed_files()  # unchanged: nothing to say
    (tmp_path / "d.toml").write_text(DECOMPOSITION.replace("0.02", "0.04"))
    with pytest.raises(ModbenchError, match=r"toy-own.*decomposition 'd.toml:near': .*d\.toml changed since"):
        spec.refuse_changed_files()


# Keys computed before run keys covered files (at commit 541530e): runs that name no file keep them.
SHIPPED_NAME_KEYS = {
    "inline": ["toy-own.mddpg-scratch.seed0.258445e963"],
    "settings": ["toy-push.mddpg-from-reach.seed0.887446a3a8", "toy-push.ddpg_her-scratch.seed0.cb3c482679"],
}


@pytest.mark.parametrize("where", SHIPPED_NAME_KEYS)
def test_a_shipped_decomposition_name_keeps_the_key_it_had(tmp_path, where):
    if where == "inline":
        matrix = _study(tmp_path, decomposition='"behind"')
    else:
        matrix = tmp_path / "m.toml"
        matrix.write_text(
            'name = "identity-shipped"\nscenarios = ["toy-push"]\narms = ["mddpg-from-reach", '
            '"ddpg_her-scratch"]\n' + BUDGET + '\n[settings]\ndecomposition = "behind"\n'
        )
    runs = load_matrix(str(matrix)).runs()
    assert [r.key for r in runs] == SHIPPED_NAME_KEYS[where]
    assert all("files" not in r.config() and r.run_settings == r.settings for r in runs)


# Committed matrices and the folders their runs were written to (each folder's README).
COMMITTED = [
    ("thesis-campaign/s1.toml", "thesis-campaign/s1"),
    ("thesis-campaign/s2.toml", "thesis-campaign/s2"),
    ("decompositions/push-first-look.toml", "decompositions/push-first-look"),
    ("crosssim", "crosssim/matrix"),  # the shipped profile
    ("crosssim/rs-push-matrix.toml", "crosssim/rs-push"),
    ("crosssim/mw-reach-to-fetch-push-matrix.toml", "crosssim/mw-to-fetch-push"),
]
REFERENCE = REPO / "reports" / "reference"


@pytest.mark.parametrize(("matrix", "folder"), COMMITTED, ids=[f for _, f in COMMITTED])
def test_every_committed_run_keeps_its_key(matrix, folder):
    """Every finished run is a run of its matrix: by its key, or standing for a run whose cap was
    raised after it stopped (``modbench.experiments.store.stand_in``)."""
    from modbench.experiments.store import stand_in

    runs = load_matrix(str(REFERENCE / matrix) if "/" in matrix else matrix).runs()
    finished = {p.parent.name for p in (REFERENCE / folder).glob("*/DONE")}
    standing = {stand_in(REFERENCE / folder, r.key, r.budget.epochs) for r in runs}
    assert finished and finished <= {r.key for r in runs} | {p.name for p in standing if p is not None}


@pytest.mark.parametrize(
    ("decomposition", "top", "message"),
    [
        ('"e.toml"', "", "decomposition 'e.toml': cannot read the decomposition file {A}/e.toml"),
        ('"bad.toml"', "", "decomposition 'bad.toml': {A}/bad.toml: not valid TOML"),
        ('"d.toml:far"', "", "decomposition 'd.toml:far': {A}/d.toml: no decomposition 'far' for"),
        ("3", "", "decomposition must be a string"),
        ('"sideways"', "", "decomposition 'sideways': unknown decomposition of modbench/ToyPush-v0"),
        ('"d.toml:near"', "[settings]\ndecomposition = 3\n", "decomposition must be a string"),
    ],
)
def test_bad_file_settings_are_one_line_naming_the_matrix_and_the_arm_and_exit_2(
    tmp_path, monkeypatch, capsys, decomposition, top, message
):
    matrix = _study(tmp_path / "A", decomposition)
    (tmp_path / "A" / "bad.toml").write_text("[[decomposition]\n")
    if top:  # a matrix-wide setting: every arm that does not set its own gets it
        shipped = 'scenarios = ["toy-push"]\narms = ["mddpg-from-reach"]\n'
        matrix.write_text('name = "identity"\n' + shipped + BUDGET + "\n" + top)
    (tmp_path / "B").mkdir()
    monkeypatch.chdir(tmp_path / "B")
    assert main(["run", "../A/m.toml", "--dry-run"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    arm = "scenario toy-own, arm mddpg-scratch"
    if top:
        arm = "scenario toy-push, arm mddpg-from-reach ([settings])"
    assert len(lines) == 1 and lines[0].startswith(f"modbench: error: ../A/m.toml: {arm}: "), lines
    assert message.format(A=tmp_path / "A") in lines[0]
    assert not (tmp_path / "B" / "results").exists() and not captured.out


def test_a_scenario_files_arm_reads_its_file_beside_the_scenario_file(tmp_path, monkeypatch):
    """Arms of a file that ``scenario_files`` names find their files beside that file; a matrix's
    own ``[settings]`` find theirs beside the matrix."""
    study = tmp_path / "study"
    (study / "scenarios").mkdir(parents=True)
    (study / "scenarios" / "d.toml").write_text(DECOMPOSITION)
    (study / "scenarios" / "mine.toml").write_text(SCENARIO.format(decomposition='"d.toml:near"'))
    matrix = study / "m.toml"
    matrix.write_text('name = "identity"\nscenario_files = ["scenarios/mine.toml"]\n' + BUDGET)
    monkeypatch.chdir(tmp_path)
    (spec,) = load_matrix(str(matrix)).runs()
    assert spec.run_settings["decomposition"] == f"{study / 'scenarios' / 'd.toml'}:near"
    assert spec.settings["decomposition"] == "d.toml:near"

    (study / "d.toml").write_text(DECOMPOSITION.replace('"near"', '"far"'))
    matrix.write_text(
        'name = "identity"\nscenarios = ["toy-push"]\narms = ["mddpg-from-reach"]\n' + BUDGET
        + '\n[settings]\ndecomposition = "d.toml:far"\n'
    )  # fmt: skip
    (spec,) = load_matrix(str(matrix)).runs()
    assert spec.run_settings["decomposition"] == f"{study / 'd.toml'}:far"


def test_train_reads_a_decomposition_file_from_the_current_folder(tmp_path, monkeypatch):
    (tmp_path / "d.toml").write_text(DECOMPOSITION)
    monkeypatch.chdir(tmp_path)
    budget = Budget(epochs=1, cycles=1)
    spec = train_spec("mddpg", {"decomposition": "d.toml"}, "modbench/ToyPush-v0", budget, 0)
    digest = hashlib.sha256(DECOMPOSITION.encode()).hexdigest()
    assert spec.config()["files"] == {"decomposition": digest} and spec.run_settings == spec.settings
    plain = train_spec("mddpg", {"decomposition": "behind"}, "modbench/ToyPush-v0", budget, 0)
    assert "files" not in plain.config()
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    with pytest.raises(ModbenchError, match="cannot read the decomposition file .*elsewhere/d.toml"):
        train_spec("mddpg", {"decomposition": "d.toml"}, "modbench/ToyPush-v0", budget, 0)


def test_run_info_records_the_scoring_version_of_every_similarity():
    agent = make_agent("mddpg", transfer="none", sources={"reach_object": "modbench/ToyReach-v0:reach"})
    agent.train("modbench/ToyPush-v0", Budget(epochs=0, test_episodes=1), seed=0)
    choices = {c["module"]: c for c in agent.run_info()["transfer"]}
    assert choices["reach_object"]["similarity"] is not None
    assert choices["reach_object"]["scoring_version"] == SCORING_VERSION
    assert choices["push"]["similarity"] is None and choices["push"]["scoring_version"] is None
