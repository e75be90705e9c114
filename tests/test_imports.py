"""The package's import graph, read from the source (ast; imports inside functions count too): no cycle
between modules, and the layers point one way: mjx_cdpr (the env) imports neither policies nor train, and
policies does not import train; inside train, each room imports only the rooms below it (TRAIN_ROOMS)."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("mjx_cdpr", "policies", "train")
# package -> the packages it must never import
FORBIDDEN = {"mjx_cdpr": ("policies", "train"), "policies": ("train",)}
# train's rooms from the ground up: the algorithms, evaluation, a run, the benchmark, the command lines
TRAIN_ROOMS = ("train.algos", "train.eval", "train.run", "train.bench", "train.cli")


def module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules() -> dict[str, pathlib.Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imported_modules(name: str, path: pathlib.Path, known) -> set[str]:
    """The package modules `name` imports anywhere in its source. `from a import b` names the submodule a.b
    when there is one, else a itself; a module's parent packages are not counted (Python has them
    initialised, or initialising, before it runs the module)."""
    is_package = path.name == "__init__.py"
    found = set()

    def add(target: str):
        while target and target not in known:  # `import a.b.c` of a non-module attribute: its module
            target = target.rpartition(".")[0]
        if target and target != name:
            found.add(target)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from its own package (or a parent of it)
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                add(sub if sub in known else source)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = package_modules()
    return {name: imported_modules(name, path, modules) for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as [m0, m1, ..., m0], or None (iterative depth-first search, sorted for a stable
    report)."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(graph, WHITE)
    for start in sorted(graph):
        if colour[start] != WHITE:
            continue
        stack = [(start, iter(sorted(graph[start])))]
        colour[start] = GREY
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                colour[node] = BLACK
                stack.pop()
            elif colour.get(child, BLACK) == GREY:
                path = [n for n, _ in stack]
                return path[path.index(child) :] + [child]
            elif colour.get(child) == WHITE:
                colour[child] = GREY
                stack.append((child, iter(sorted(graph[child]))))
    return None


def test_the_graph_sees_the_package():
    graph = import_graph()
    assert {"mjx_cdpr.env", "mjx_cdpr.cables", "policies.model", "train.run.loop", "train.cli.bench"} <= set(graph)
    # imports inside functions count: the package's lazy env import and trainer.build_policy's policies import
    assert "mjx_cdpr.env" in graph["mjx_cdpr"] and "policies" in graph["train.run.trainer"]
    assert "mjx_cdpr.cables" in graph["mjx_cdpr.robot"]


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_layers_point_one_way():
    bad = [
        f"{name} imports {target}"
        for name, targets in import_graph().items()
        for target in sorted(targets)
        if target.split(".")[0] in FORBIDDEN.get(name.split(".")[0], ())
    ]
    assert not bad, "; ".join(bad)


def room_of(module: str) -> str | None:
    return next((room for room in TRAIN_ROOMS if module == room or module.startswith(room + ".")), None)


def test_every_train_module_is_in_a_room():
    loose = [name for name in import_graph() if name.startswith("train.") and room_of(name) is None]
    assert not loose, loose


def test_train_rooms_point_down():
    up = [
        f"{name} imports {target}"
        for name, targets in import_graph().items()
        if room_of(name)
        for target in sorted(targets)
        if room_of(target) and TRAIN_ROOMS.index(room_of(target)) > TRAIN_ROOMS.index(room_of(name))
    ]
    assert not up, "; ".join(up)


def test_find_cycle_reports_the_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set()}
    assert find_cycle(graph) == ["a", "b", "c", "a"]
    graph["c"] = {"d"}
    assert find_cycle(graph) is None
