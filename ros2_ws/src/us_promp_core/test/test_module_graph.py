"""The package's imports run one way: the file format knows no model, the models know no loader."""
import ast
from pathlib import Path

import us_promp_core

PACKAGE = Path(us_promp_core.__file__).resolve().parent


def package_imports() -> dict[str, set[str]]:
    """Module name -> the package modules it imports (relative imports, any depth in the file)."""
    graph = {}
    for path in PACKAGE.glob("*.py"):
        if path.stem == "__init__":
            continue
        imported = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                imported |= {node.module} if node.module else {alias.name for alias in node.names}
        graph[path.stem] = imported
    return graph


def test_the_import_graph_is_acyclic():
    graph = package_imports()
    done: set[str] = set()
    while len(done) < len(graph):
        ready = {name for name, deps in graph.items() if name not in done and deps <= done}
        assert ready, f"import cycle among {sorted(set(graph) - done)}"
        done |= ready


def test_layers():
    graph = package_imports()
    models = {"interaction_promp", "interval_promp"}
    users = {"loading", "selection"}  # the top layer: modules that use the model classes
    assert graph["model_file"] == set()  # the format knows arrays and a class name only
    for name, deps in graph.items():
        if name != "loading":
            assert "loading" not in deps, name
        if name not in models | users:
            assert not deps & models, f"{name} imports a model class"
        if name in models:
            assert not deps & users, f"{name} imports {deps & users}"
    assert "selection" not in set().union(*graph.values())  # nothing in the package builds on it
    assert graph["interval_promp"] & models == {"interaction_promp"}


def test_interval_uses_only_methods_of_ipromp():
    """IntervalIProMP reaches no IProMP data member: every underscored name it uses on another
    object (its upper / lower IProMP, or a model it builds) is a method of IProMP's protected API."""
    from us_promp_core import IProMP

    tree = ast.parse((PACKAGE / "interval_promp.py").read_text())
    used = {
        node.attr
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute)
        and node.attr.startswith("_")
        and not node.attr.startswith("__")
        and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls", "model"))
    }
    assert used, "the check found nothing to check"
    data = {name for name in used if not callable(getattr(IProMP, name, None))}
    assert not data, f"IntervalIProMP uses IProMP internals {sorted(data)}"
