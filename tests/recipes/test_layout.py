"""The recipes' modules import downwards only: no script imports another script, no circle."""

import ast
from pathlib import Path

RECIPES = Path(__file__).resolve().parents[2] / "recipes"
#: the command-line scripts; the other modules are what they are built from
SCRIPTS = {"train", "retest", "sweep", "analyse_replay", "inspect_policy", "render"}


def recipe_imports(path: Path) -> set[str]:
    """The ``recipes`` modules a file imports, at its top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "recipes":
                found.update(alias.name for alias in node.names)
            elif node.module.startswith("recipes."):
                found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[1] for a in node.names if a.name.startswith("recipes."))
    return found


def import_graph() -> dict[str, set[str]]:
    return {p.stem: recipe_imports(p) - {p.stem} for p in RECIPES.glob("*.py") if p.stem != "__init__"}


def test_no_recipe_script_is_imported_by_another_module():
    graph = import_graph()
    offenders = {module: imports & SCRIPTS for module, imports in graph.items() if imports & SCRIPTS}
    assert not offenders, f"modules importing a script: {offenders}"


def test_recipe_modules_have_no_import_circle():
    graph = import_graph()
    done, path = set(), []

    def visit(module: str) -> None:
        if module in path:
            raise AssertionError("import circle: " + " -> ".join(path[path.index(module) :] + [module]))
        if module in done:
            return
        path.append(module)
        for imported in sorted(graph.get(module, ())):
            visit(imported)
        path.pop()
        done.add(module)

    for module in sorted(graph):
        visit(module)


def test_the_graph_sees_imports_inside_functions(tmp_path):
    # the check above would pass vacuously if it missed the imports that dodge a circle
    (tmp_path / "x.py").write_text("def f():\n    from recipes.train import train\n    from recipes import sweep\n")
    assert recipe_imports(tmp_path / "x.py") == {"train", "sweep"}
