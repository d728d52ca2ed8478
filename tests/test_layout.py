# The repository's layout: light `import teleop_gym`, no import cycles, declared dependencies.
"""Checks of how the three packages fit together, read from the source (``ast``), not run.

* ``import teleop_gym`` in a fresh interpreter loads none of the heavy or optional modules;
* ``benchmarks/`` and ``baselines/`` never touch ``sys.path`` (they are packages run from the
  repository root: ``python -m benchmarks.paper``, ``python -m baselines.train``);
* the graph of intra-project imports (module level, inside functions and under
  ``TYPE_CHECKING``) has no cycle;
* every third-party module a package imports is a dependency it declares in
  ``pyproject.toml`` (teleop_gym: core; benchmarks: core + ``bench``; baselines: core + ``rl``;
  tests: core + ``test``);
* ``.ci/run`` runs the README's test command verbatim, and that command installs every extra.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("teleop_gym", "benchmarks", "baselines")
HEAVY = ("pybullet", "cvxpy", "tqdm", "yaml", "torch", "matplotlib", "ray", "imageio", "numba")


def _read_pyproject() -> dict:
    try:
        import tomllib
    except ImportError:  # Python 3.10
        tomllib = pytest.importorskip("tomli")
    with open(REPO / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)


# ---------------------------------------------------------------- what `import teleop_gym` costs


@pytest.mark.parametrize("module", ["teleop_gym", "teleop_gym.env"])
def test_import_is_light(module: str) -> None:
    """Importing the package (or the env module ``gym.make`` loads) pulls in no physics
    engine, solver, plotting, progress bar, YAML or torch: those load on first use."""
    code = f"import {module}, sys; print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]", f"import {module} loads {result.stdout.strip()}"


# ---------------------------------------------------------------- sources


def _modules(package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every module of ``package`` (results and models
    folders hold data, not code)."""
    found = {}
    for path in sorted((REPO / package).rglob("*.py")):
        rel = path.relative_to(REPO)
        if {"results", "models", "__pycache__"} & set(rel.parts):
            continue
        parts = list(rel.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


MODULES = {name: path for package in PACKAGES for name, path in _modules(package).items()}


def _is_main_guard(node: ast.stmt) -> bool:
    """``if __name__ == "__main__":`` -- the code of the program ``python -m pkg.mod``
    (module ``__main__``), which never runs when the module is imported."""
    test = getattr(node, "test", None)
    return (
        isinstance(node, ast.If)
        and isinstance(test, ast.Compare)
        and isinstance(test.left, ast.Name)
        and test.left.id == "__name__"
        and len(test.comparators) == 1
        and isinstance(test.comparators[0], ast.Constant)
        and test.comparators[0].value == "__main__"
    )


def _is_type_checking(node: ast.stmt) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")
    )


def _imports(
    tree: ast.Module, skip_guarded: bool = False, type_checking: bool = False
) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement that runs when the module is imported or its functions are
    called: module level and inside functions; not under a main guard at module level, nor
    under ``if TYPE_CHECKING:`` unless ``type_checking`` (a type checker follows those: a
    circle through them is a circle of the design). ``skip_guarded``: leave out imports in a
    ``try`` that catches ImportError (optional imports)."""

    def catches_import_error(node: ast.Try) -> bool:
        for handler in node.handlers:
            names = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
            if any(isinstance(n, ast.Name) and n.id in ("ImportError", "ModuleNotFoundError")
                   for n in names):  # fmt: skip
                return True
        return False

    def walk(node: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            elif _is_type_checking(child) and not type_checking:
                continue
            elif skip_guarded and isinstance(child, ast.Try) and catches_import_error(child):
                for part in (child.handlers, child.orelse, child.finalbody):
                    for stmt in part:
                        yield from walk(ast.Module(body=[stmt], type_ignores=[]))
            else:
                yield from walk(child)

    body = [stmt for stmt in tree.body if not _is_main_guard(stmt)]
    yield from walk(ast.Module(body=body, type_ignores=[]))


def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


# ---------------------------------------------------------------- sys.path


@pytest.mark.parametrize("package", ["benchmarks", "baselines"])
def test_no_sys_path_edits(package: str) -> None:
    offenders = [str(p.relative_to(REPO)) for name, p in MODULES.items()
                 if name.split(".")[0] == package and "sys.path" in p.read_text()]  # fmt: skip
    assert not offenders, f"modules that touch sys.path: {offenders}"


# ---------------------------------------------------------------- import cycles


def _resolve(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The project modules an import statement of ``module`` imports (empty: none).

    A submodule's implicit import of its own parent packages is not an edge: the parent is
    always initialised first, whatever the submodule imports."""
    targets = []
    if isinstance(node, ast.Import):
        for alias in node.names:
            name = alias.name
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name:
                targets.append(name)
        return targets
    if node.level:
        base = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
        for _ in range(node.level - 1):
            base = base.rpartition(".")[0]
        base = f"{base}.{node.module}" if node.module else base
    else:
        base = node.module or ""
    for alias in node.names:
        if f"{base}.{alias.name}" in MODULES:  # `from pkg import submodule`
            targets.append(f"{base}.{alias.name}")
        elif base in MODULES:
            targets.append(base)
    return targets


def _graph() -> dict[str, set[str]]:
    """Intra-project imports, module -> the modules it imports (``TYPE_CHECKING`` ones too)."""
    graph: dict[str, set[str]] = {name: set() for name in MODULES}
    for name, path in MODULES.items():
        for node in _imports(_parse(path), type_checking=True):
            graph[name].update(t for t in _resolve(name, node) if t != name)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each as one
    cycle through it, sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(_one_cycle(graph, c) for c in components)


def _one_cycle(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """A shortest cycle through the first module of a component: ``[a, b, ..., a]``."""
    start, members = component[0], set(component)
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & members):
            if w == start:
                return [*paths[v], start]
            if w not in paths:
                paths[w] = [*paths[v], w]
                queue.append(w)
    return component


def test_the_graph_sees_the_imports() -> None:
    """The resolver on known edges: relative, absolute and function-level imports."""
    graph = _graph()
    assert "benchmarks.sweep" in graph["benchmarks.run"]  # `from . import sweep`
    assert "benchmarks.paper" in graph["benchmarks.run"]  # `from .paper import (...)`
    assert "benchmarks._common" in graph["benchmarks.paper"]  # `from ._common import ...`
    assert "benchmarks.report" in graph["benchmarks.sweep"]
    assert "baselines.policies" in graph["benchmarks._common"]  # inside a function
    assert "teleop_gym.runner" in graph["benchmarks._common"]  # `from teleop_gym.runner`
    assert "baselines.common" in graph["baselines.train"]
    # a stage module's main guard (the program) is not the module: no edge back to paper
    assert "benchmarks.paper" not in graph["benchmarks.sweep"]


def test_no_import_cycle_through_benchmarks_or_baselines() -> None:
    """No module of benchmarks/ or baselines/ imports one that imports it back."""
    cycles = [c for c in _cycles(_graph()) if any(m.split(".")[0] != "teleop_gym" for m in c)]
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_import_cycle_in_teleop_gym() -> None:
    cycles = [c for c in _cycles(_graph()) if all(m.split(".")[0] == "teleop_gym" for m in c)]
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_signal_types_are_a_leaf() -> None:
    """``teleop_gym.signals`` (Role, Tick, Unstable, Unsupported) is the leaf every layer takes
    the shared types from: at run time it imports only ``teleop_gym.checks``, which imports
    nothing of the project."""
    graph = _graph()
    assert graph["teleop_gym.signals"] == {"teleop_gym.checks"}, graph["teleop_gym.signals"]
    assert graph["teleop_gym.checks"] == set(), graph["teleop_gym.checks"]
    for user in ("teleop_gym.system", "teleop_gym.batch"):
        assert "teleop_gym.signals" in graph[user]


def test_no_stage_imports_the_command_line() -> None:
    """``benchmarks.run`` (the suite's command line) imports the stages; no module imports it
    when imported (a stage run as a program reaches it from its ``__main__`` block only)."""
    graph = _graph()
    assert {"benchmarks.paper", "benchmarks.sweep", "benchmarks.stats"} <= graph["benchmarks.run"]
    assert not [m for m, targets in graph.items() if "benchmarks.run" in targets]


def test_teleop_gym_does_not_import_benchmarks_or_baselines() -> None:
    graph = _graph()
    wrong = sorted((a, b) for a, targets in graph.items() for b in targets
                   if a.startswith("teleop_gym") and not b.startswith("teleop_gym"))  # fmt: skip
    assert not wrong, f"teleop_gym imports the tools beside it: {wrong}"


# ---------------------------------------------------------------- declared dependencies


def _req_name(requirement: str) -> str:
    match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement.strip())
    assert match, requirement
    return _canonical(match.group(0))


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


# Imported directly, installed by a declared dependency: stable-baselines3 brings torch.
_BROUGHT_BY = {"torch": "stable-baselines3"}


def _declared(*extras: str) -> set[str]:
    project = _read_pyproject()["project"]
    names = {_req_name(r) for r in project["dependencies"]}
    for extra in extras:
        names |= {_req_name(r) for r in project["optional-dependencies"][extra]}
    return names


def _third_party(paths: list[Path], local: set[str]) -> dict[str, list[str]]:
    """Top-level third-party module -> the files that import it (optional imports in a
    ``try``/``except ImportError`` left out)."""
    stdlib = set(sys.stdlib_module_names)
    found: dict[str, list[str]] = {}
    for path in paths:
        for node in _imports(_parse(path), skip_guarded=True):
            if isinstance(node, ast.ImportFrom) and node.level:
                continue
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
            for name in names:
                top = name.split(".")[0]
                if top not in stdlib and top not in local:
                    found.setdefault(top, []).append(str(path.relative_to(REPO)))
    return found


@pytest.mark.parametrize(
    ("where", "extras"),
    [
        (
            "teleop_gym",
            ("certificates", "render", "cluster", "video", "rl"),
        ),  # imported on first use only (rl: the SB3 adapter, teleop_gym.sb3)
        ("benchmarks", ("bench", "rl")),  # rl: the learned rows, PPO in bench_vector
        ("baselines", ("rl", "cluster", "offline")),
        ("tests", ("test",)),
    ],
)
def test_third_party_imports_are_declared(where: str, extras: tuple[str, ...]) -> None:
    """What each part imports is installed by ``pip install -e ".[<its extras>]"``."""
    if where == "tests":
        paths = sorted((REPO / "tests").glob("*.py"))
        local = {*PACKAGES, *(p.stem for p in paths)}
    else:
        paths = [p for name, p in MODULES.items() if name.split(".")[0] == where]
        local = set(PACKAGES)
    declared = _declared(*extras)
    dists = metadata.packages_distributions()
    missing = {}
    for module, files in sorted(_third_party(paths, local).items()):
        owners = {_canonical(d) for d in dists.get(module, [])}
        if module in _BROUGHT_BY:
            owners.add(_BROUGHT_BY[module])
        if not owners & declared:
            missing[module] = (sorted(owners) or ["not installed"], sorted(set(files)))
    assert not missing, f"imported but not declared for {where} {list(extras)}: {missing}"


# ---------------------------------------------------------------- the README's commands


def _readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    block = text.split("## Two commands", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_ci_runs_the_readme_test_command() -> None:
    commands = _readme_commands()
    assert len(commands) == 2, commands
    test_command = commands[1]
    suite = 'python -m pytest -q -n auto --dist loadgroup -m "not integration"'
    assert test_command.endswith(suite), test_command
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    assert test_command in ci, f".ci/run does not run the README's test command {test_command!r}"
    # and the group that command leaves out, after it: CI runs every test
    rest = "python -m pytest -q -n auto --dist loadgroup -m integration"
    assert rest in ci and ci.index(rest) > ci.index(test_command), ".ci/run skips a group"


def test_the_integration_group_is_declared_and_holds_the_extras_runs() -> None:
    """The marker is registered (a typo would deselect nothing) and the group holds what the
    README says it does: Ray, the site in Chromium and the GUI session by their fixtures
    (conftest.py), training and the installs by their own marker."""
    import ast

    markers = _read_pyproject()["tool"]["pytest"]["ini_options"]["markers"]
    assert any(m.startswith("integration:") for m in markers), markers
    conftest = ast.parse((REPO / "tests" / "conftest.py").read_text())
    (fixtures,) = [ast.literal_eval(node.value) for node in conftest.body
                   if isinstance(node, ast.Assign)
                   and getattr(node.targets[0], "id", "") == "INTEGRATION_FIXTURES"]  # fmt: skip
    assert {"local_ray", "site", "virtual_display"} <= fixtures
    marked = set()
    for path in (REPO / "tests").glob("test_*.py"):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and any(
                ast.unparse(d) == "pytest.mark.integration" for d in node.decorator_list
            ):
                marked.add(node.name)
    for name in ("test_study_trains_evaluates_and_reports_paired_effects",
                 "test_wheel_installs_and_runs_an_episode_outside_the_repo",
                 "test_train_save_reload_evaluate"):  # fmt: skip
        assert name in marked, name


def test_the_test_command_installs_every_extra() -> None:
    test_command = _readme_commands()[1]
    match = re.search(r'-e "\.\[([^\]]*)\]"', test_command)
    assert match, test_command
    installed = {e.strip() for e in match.group(1).split(",")}
    assert installed == set(_read_pyproject()["project"]["optional-dependencies"])


def test_ci_fails_when_an_install_of_the_test_command_fails(tmp_path) -> None:
    """``set -e`` spares every command of an ``&&`` list but the last: a failed install would
    end the chain and let the linters' status pass for the whole run. ``.ci/run`` with the
    test command's first step failing must exit non-zero before the linters."""
    import subprocess

    test_command = _readme_commands()[1]
    script = (REPO / ".ci" / "run").read_text()
    for part in ('cd "$(dirname "$0")/.."', test_command, "ruff check .", "command -v apt-get"):
        assert part in script, part  # (each is replaced below)
    script = script.replace('cd "$(dirname "$0")/.."', f"cd {tmp_path}")
    script = script.replace(test_command, "false && python -m pip --version && true")
    script = script.replace("ruff check .", "echo linted").replace("command -v apt-get", "false")
    run = tmp_path / "run"
    run.write_text(script)
    done = subprocess.run(["bash", str(run)], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PATH": os.environ["PATH"]})  # fmt: skip
    assert done.returncode != 0 and "linted" not in done.stdout, done.stdout + done.stderr
