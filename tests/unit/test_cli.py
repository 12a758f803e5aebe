import subprocess
import sys

from modbench.cli import main


def _run(*args):
    return subprocess.run(
        [sys.executable, "-m", "modbench", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_tasks_lists_every_task_with_its_modules(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    for task, graph in [
        ("modbench/FetchReach-v0", "reach[reach]"),
        ("modbench/FetchPush-v0", "reach_object[reach] -> push[push]"),
        ("modbench/FetchPickAndPlace-v0", "reach_object[reach] -> carry[carry]"),
        ("modbench/FetchSlide-v0", "reach_object[reach] -> slide[slide]"),
        ("modbench/ToyPush-v0", "reach_object[reach] -> push[push]"),
    ]:
        line = next(line for line in out.splitlines() if line.startswith(task))
        assert graph in line


def test_listing_tasks_loads_no_simulator():
    code = (
        "import sys; from modbench.cli import main; main(['tasks']); "
        "print(sorted(m for m in sys.modules if m.startswith(('mujoco', 'gymnasium_robotics'))))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip().endswith("[]")


def test_check_passes_on_the_toy_task():
    result = _run("check", "modbench/ToyPush-v0")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "8/8 checks passed" in result.stdout


def test_unknown_task_is_one_line_and_exit_2():
    result = _run("check", "modbench/FetchPsuh-v0")
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "unknown task 'modbench/FetchPsuh-v0'" in result.stderr
    assert "Traceback" not in result.stderr


def test_unknown_command_exits_2():
    assert _run("frobnicate").returncode == 2
