"""Imports run one way: no cycle among the project's modules, function-level imports counted."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]
#: import name -> folder (tasks/ and baselines/ install as modbench.tasks and modbench.baselines)
PACKAGES = {
    "modbench": ROOT / "modbench",
    "modbench.tasks": ROOT / "tasks",
    "modbench.baselines": ROOT / "baselines",
}


def _modules() -> dict[str, pathlib.Path]:
    found = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            found[".".join([package, *parts])] = path
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports anywhere in its file: ``import`` statements at any
    level, the package root included, and every string that names a project module (an
    ``importlib.import_module`` target, an entry point ``module:Class``, ``python -m module``)."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        imported = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                named = node.value.split(":", 1)[0]
                if named in modules and named != "modbench":
                    imported.add(named)
            if (
                isinstance(node, ast.ImportFrom)
                and node.level == 0
                and (node.module or "").startswith("modbench")
            ):
                target = node.module or ""
                names = {f"{target}.{a.name}" for a in node.names}
                imported |= names & set(modules)
                if not names <= set(modules):  # not submodules alone: names defined in target itself
                    while target not in modules and "." in target:
                        target = target.rsplit(".", 1)[0]
                    imported.add(target)
            elif isinstance(node, ast.Import):
                imported |= {a.name for a in node.names} & set(modules)
        graph[name] = imported & set(modules) - {name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_among_the_project_modules():
    graph = import_graph()
    assert len(graph) > 40 and "modbench.core.registry" in graph
    assert cycles(graph) == []


def test_the_registry_imports_no_task_and_no_agent():
    imported = import_graph()["modbench.core.registry"]
    assert not {
        m for m in imported if m.startswith(("modbench.tasks", "modbench.baselines", "modbench.mddpg.agent"))
    }


#: The layers, lowest first: a module imports only from its own layer or those below it.
LAYERS = (
    ("modbench.core",),
    ("modbench.learn", "modbench.tasks"),
    ("modbench.mddpg", "modbench.baselines"),
    ("modbench.experiments",),
    ("modbench.analysis",),
    ("modbench.reporting", "modbench.dev"),
    ("modbench.cli",),
)


def layer(module: str) -> int:
    for rank, packages in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in packages):
            return rank
    return len(LAYERS)  # modbench's own __init__ and __main__: the top


def test_imports_run_one_way_through_the_layers():
    graph = import_graph()
    assert all(layer(m) < len(LAYERS) for m in graph if m not in ("modbench", "modbench.__main__"))

    upward = sorted(f"{m} -> {i}" for m, imported in graph.items() for i in imported if layer(i) > layer(m))
    assert upward == []


def test_the_layer_check_sees_an_upward_import():
    assert layer("modbench.core.spec") < layer("modbench.learn.ddpg") < layer("modbench.cli")
    assert layer("modbench.tasks.fetch") == layer("modbench.learn.training")


def test_a_string_naming_a_module_and_the_package_root_count_as_imports():
    graph = import_graph()
    assert {"modbench.tasks", "modbench.baselines"} <= graph["modbench.experiments.builtins"]  # importlib
    assert layer("modbench") == len(LAYERS)  # the package root is the top: no layer may import it


#: What the report may not reach: the simulators' side (tasks), the agents and the learner, the
#: module repository, and the builtins that load them.
SIMULATOR_SIDE = (
    "modbench.tasks", "modbench.baselines", "modbench.mddpg", "modbench.learn",
    "modbench.experiments.builtins",
)  # fmt: skip


def test_analysis_and_reporting_import_nothing_that_runs_a_simulator_or_reads_the_repository():
    graph = import_graph()
    reached = sorted(
        f"{module} -> {imported}"
        for module, imports in graph.items()
        if module.startswith(("modbench.analysis", "modbench.reporting"))
        for imported in imports
        if imported.startswith(SIMULATOR_SIDE)
    )
    assert reached == []
