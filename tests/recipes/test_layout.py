"""The recipes' modules import downwards only: no script imports another script, no circle; the
scripts import the package and the recipes from the install, not from a path they edit."""

import ast
import os
import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]
RECIPES = REPOSITORY / "recipes"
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


def import_path_edits(path: Path) -> list[str]:
    """Where a file touches ``sys.path``, or ``PYTHONPATH`` for the processes it starts, as ``line: what``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and node.attr == "path" and getattr(node.value, "id", None) == "sys":
            found.append((node.lineno, "sys.path"))
        elif isinstance(node, ast.ImportFrom) and node.module == "sys" and any(a.name == "path" for a in node.names):
            found.append((node.lineno, "from sys import path"))
        elif isinstance(node, ast.Constant) and node.value == "PYTHONPATH":
            found.append((node.lineno, "PYTHONPATH"))
    return [f"{line}: {what}" for line, what in sorted(found)]


def test_no_script_edits_the_import_path():
    # `recipes` is a package of the install (pyproject.toml). A script that puts the checkout on
    # sys.path, or on PYTHONPATH for its workers, hides an install that lacks it, which a worker
    # that Ray or SLURM starts on another machine does not get
    offenders = {
        str(path.relative_to(REPOSITORY)): edits
        for folder in ("recipes", "benchmarks")
        for path in sorted((REPOSITORY / folder).rglob("*.py"))
        if (edits := import_path_edits(path))
    }
    assert not offenders, f"scripts that edit the import path: {offenders}"


def test_the_import_path_check_sees_each_way_of_editing_it(tmp_path):
    script = tmp_path / "x.py"
    script.write_text(
        "import os, sys\n"
        "from sys import path\n"
        "if __package__ in (None, ''):\n"
        "    sys.path.insert(0, '..')\n"
        "os.environ['PYTHONPATH'] = '..'\n"
        "ray_init = {'runtime_env': {'env_vars': {'PYTHONPATH': '..'}}}\n"
    )
    assert import_path_edits(script) == ["2: from sys import path", "4: sys.path", "5: PYTHONPATH", "6: PYTHONPATH"]


def test_a_new_interpreter_anywhere_imports_this_checkouts_recipes(tmp_path):
    # what a submitit job or a Ray actor is: the environment's interpreter, started in another
    # folder, with no PYTHONPATH pointing at the checkout
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = "import recipes.collectors, torchrl_herdt; print(recipes.__file__); print(torchrl_herdt.__file__)"
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{result.stderr}\n(an install older than pyproject.toml: pip install -e .)"
    recipes_file, library_file = map(Path, result.stdout.split())
    assert recipes_file == RECIPES / "__init__.py"
    assert library_file == REPOSITORY / "torchrl_herdt" / "__init__.py"
