"""tasks/ and baselines/ install as modbench.tasks and modbench.baselines, editable and as a wheel."""

import pathlib
import subprocess
import sys
import zipfile

import pytest

import modbench.baselines
import modbench.tasks

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_editable_install_maps_the_top_level_folders():
    assert pathlib.Path(modbench.tasks.__file__).resolve() == ROOT / "tasks" / "__init__.py"
    assert pathlib.Path(modbench.baselines.__file__).resolve() == ROOT / "baselines" / "__init__.py"


@pytest.mark.slow
def test_wheel_holds_and_imports_the_subpackages(tmp_path):
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            tmp_path,
            ROOT,
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("modbench-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "modbench/tasks/fetch.py" in names and "modbench/baselines/__init__.py" in names
    assert not any(n.startswith(("tasks/", "baselines/")) for n in names)
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", target, wheel],
        check=True,
        capture_output=True,
    )
    code = "import modbench.tasks, modbench.baselines; print(modbench.tasks.__file__)"
    out = subprocess.run(
        [sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(target)!r}); " + code],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    ).stdout
    assert out.strip().startswith(str(target))
