"""The package's shape: no import circles, module-level imports, one YAML, the console script."""

import ast
import pathlib
import subprocess
import sys

import sb3_vgcrl

PACKAGE = pathlib.Path(sb3_vgcrl.__file__).parent
ROOT = PACKAGE.parent


def imports_of(path: pathlib.Path):
    """The sb3_vgcrl modules a module imports, and whether any import sits inside a function."""
    tree = ast.parse(path.read_text())
    names, local = set(), []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            names |= {m for m in modules if m.startswith("sb3_vgcrl.") or m == "sb3_vgcrl"}
            if node.col_offset > 0:
                local.append(node.lineno)
    return names, local


def module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_circles_between_modules():
    graph = {module_name(p): imports_of(p)[0] for p in PACKAGE.rglob("*.py")}
    graph = {m: {d for d in deps if d in graph and d != "sb3_vgcrl" and d != m} for m, deps in graph.items()}
    visiting, done = set(), set()

    def visit(module, chain):
        assert module not in visiting, f"import circle: {' -> '.join(chain + [module])}"
        if module in done:
            return
        visiting.add(module)
        for dep in sorted(graph[module]):
            visit(dep, chain + [module])
        visiting.discard(module)
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


def test_the_algorithm_and_the_commands_import_at_module_level():
    for name in ("vgcrl_sac", "callbacks", "buffer", "train", "enjoy", "evaluate", "plot", "runs", "metrics", "cli"):
        _, local = imports_of(PACKAGE / f"{name}.py")
        assert not local, f"{name}.py imports inside functions at lines {local}"


def test_one_copy_of_the_hyperparameter_file():
    zoo = ROOT / "zoo_hyperparams" / "vgcrl_sac.yml"
    assert zoo.is_symlink() and zoo.resolve() == (PACKAGE / "data" / "vgcrl_sac.yml").resolve()


def test_console_script_runs_the_commands():
    script = pathlib.Path(sys.executable).with_name("sb3-vgcrl")
    result = subprocess.run([str(script), "train", "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "--env" in result.stdout
    result = subprocess.run([str(script), "fly"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "invalid choice: 'fly'" in result.stderr
