"""No import cycles: every warpdem module imports on its own and in any order, and no module imports
another that imports it back (function-level imports included, which would only hide a cycle)."""

import ast
import os
import pathlib
import subprocess
import sys
import textwrap

import pytest

import warpdem

ROOT = pathlib.Path(warpdem.__file__).resolve().parent.parent


def _modules() -> dict:
    """{dotted name: source path} of every module of the package (``warpdem/kernels`` is a symlink:
    followed). ``warpdem.__main__`` runs the command line when imported, so it is left out."""
    out = {}
    package = ROOT / "warpdem"
    for dirpath, _dirs, files in os.walk(package, followlinks=True):
        for name in files:
            if not name.endswith(".py"):
                continue
            path = pathlib.Path(dirpath) / name
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            dotted = ".".join(parts)
            if dotted != "warpdem.__main__":
                out[dotted] = path
    return dict(sorted(out.items()))


MODULES = _modules()


def _run(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)


def test_the_module_list_is_complete():
    # The walk must see the solver parts and the kernels behind the symlink, or the tests below are empty.
    assert {"warpdem.solver.facade", "warpdem.solver.blocks", "warpdem.kernels.bodies"} <= set(MODULES)
    assert len(MODULES) > 40


@pytest.mark.parametrize("order", ["sorted", "reversed"])
def test_all_modules_import_in_a_fresh_interpreter_in_order(order):
    names = list(MODULES) if order == "sorted" else list(reversed(MODULES))
    result = _run(f"import importlib\nfor name in {names!r}:\n    importlib.import_module(name)\n")
    assert result.returncode == 0, result.stderr[-3000:]


def test_each_module_imports_alone():
    """One fresh process per module: a parent that has imported only third-party packages (Warp's import
    dominates the start-up) forks a child per module, which imports that module and nothing else first."""
    code = textwrap.dedent(
        f"""
        import importlib, os, sys, traceback
        import numpy, warp  # noqa: F401  third-party only: no warpdem module is loaded before the fork
        assert not [m for m in sys.modules if m.startswith("warpdem")]
        failed = []
        for name in {list(MODULES)!r}:
            pid = os.fork()
            if pid == 0:
                try:
                    importlib.import_module(name)
                except BaseException:
                    traceback.print_exc()
                    os._exit(1)
                os._exit(0)
            _, status = os.waitpid(pid, 0)
            if status != 0:
                failed.append(name)
        print("FAILED", failed)
        sys.exit(1 if failed else 0)
        """
    )
    result = _run(code)
    assert result.returncode == 0, result.stdout[-1000:] + result.stderr[-3000:]


def _imports(name: str, path: pathlib.Path) -> set:
    """warpdem modules that ``name`` imports anywhere in its source (module level or in functions)."""
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:  # "from package import module" imports the module
                full = f"{target}.{alias.name}"
                found.add(full if full in MODULES else target)
    return {m for m in found if m in MODULES and m != name}


def test_no_import_cycle_even_through_function_level_imports():
    graph = {name: _imports(name, path) for name, path in MODULES.items()}
    cycles = []
    state = {}  # name -> 1 while on the path, 2 when done

    def visit(name, path):
        state[name] = 1
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                cycles.append(path[path.index(dep) :] + [dep] if dep in path else [name, dep])
            elif dep not in state:
                visit(dep, path + [dep])
        state[name] = 2

    for name in graph:
        if name not in state:
            visit(name, [name])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)
