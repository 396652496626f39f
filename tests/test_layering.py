"""The layering of docs/ARCHITECTURE.md, checked on the source with `ast`.

- Packages import downwards only: the top-level vocabulary (errors, settings, result, flags)
  < steering < kernels < world < problem < nlp < planners < io < bench < cli. Inside one
  package any order is allowed (no cycles, below).
- The generator (`kinorrt.codegen`) may import only `kinorrt.errors` and `kinorrt.steering.artifacts`
  (and its command, `kinorrt.codegen.cli`, and its array API, `kinorrt.codegen.api`, the loader
  `kinorrt.steering.model`, to compile what it
  wrote); the runtime never imports `kinorrt.codegen` or sympy.
- No import cycles between modules (imports at module top and inside functions; imports
  under ``if TYPE_CHECKING:`` do not run and are left out of the cycle check).
- Imports inside functions only where `LAZY` names the reason: optional extras and the lazy
  dispatch of the command line.

`KNOWN` lists violations in files being rewritten by other engineers right now (issue 12);
the integrator empties it once their branches land.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# package order, bottom to top; the top-level modules are layer 0
LAYERS = ("steering", "kernels", "world", "problem", "nlp", "planners", "io", "bench", "cli")
TOP_LEVEL = {"kinorrt.errors", "kinorrt.settings", "kinorrt.result", "kinorrt.flags"}
FACADE = "kinorrt"      # kinorrt/__init__.py re-exports the errors and steering.model
CODEGEN_MAY_USE = {"kinorrt.errors", "kinorrt.steering.artifacts"}
CODEGEN_CLI_MAY_USE = CODEGEN_MAY_USE | {"kinorrt.steering.model", "kinorrt.io.paths"}

# imports allowed inside functions: (importing module, imported module) -> why
LAZY = {
    ("kinorrt.bench.executors", "distributed"): "optional extra: kinorrt[cluster]",
    ("kinorrt.bench.ompl_peer", "ompl"): "optional extra: kinorrt[ompl], in the child process",
    ("kinorrt.bench.report", "matplotlib"): "plotting only: tables need no matplotlib",
    ("kinorrt.bench.report", "matplotlib.pyplot"): "plotting only, after matplotlib.use",
    ("kinorrt.bench.report", "kinorrt.io.plot"): "plotting only (matplotlib)",
    ("kinorrt.cli.plan", "kinorrt.io.plot"): "--plot only (matplotlib)",
    ("kinorrt.cli.plan", "kinorrt.io.plot_time"): "--plot-time / --plot-3d only (matplotlib)",
    ("kinorrt.cli.plan", "kinorrt.nlp.refine"): "--refine only (casadi)",
    ("kinorrt.cli.plan", "kinorrt.nlp.solver"): "--nlp only (casadi)",
    ("kinorrt.cli.bench", "kinorrt.bench.campaign"): "lazy CLI dispatch: a campaign file",
    ("kinorrt.result", "scipy.interpolate"): "DenseTrajectory.states only (0.3-0.8 s import)",
    ("kinorrt.steering.model", "casadi"): "the serialized backend only",
    ("kinorrt.planners.core", "kinorrt.planners.nlp"): "NLP edges only (scipy.integrate and "
                                                       "scipy.interpolate: 0.3-0.8 s import)",
    ("kinorrt.planners.refinement", "kinorrt.nlp.route"): "casadi (1.5 s import), only when a "
                                                            "kino-informed planner is made",
}

# Known violations, owned by other engineers (issue 12); the integrator empties this.
KNOWN: set[tuple[str, str]] = set()


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("kinorrt", "codegen"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(("kinorrt",) + parts if pkg == "codegen" else parts)] = f
    return out


GEN = "kinorrt.codegen"      # the generator, installed as a subpackage; not a runtime layer


def _gen(module: str) -> bool:
    return module == GEN or module.startswith(GEN + ".")


def _runtime(module: str) -> bool:
    return module.split(".")[0] == "kinorrt" and not _gen(module)


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or \
        (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _targets(node, module: str) -> list[str]:
    """The modules an import statement loads (``from a import b``: a.b when it is a module)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        pkg = module.split(".")
        if not MODULES.get(module, Path()).name == "__init__.py":
            pkg = pkg[:-1]
        pkg = pkg[:len(pkg) - node.level + 1]
        base = ".".join(pkg + ([base] if base else []))
    subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]
    return subs if len(subs) == len(node.names) else [base] + subs


def _imports(module: str) -> list[tuple[str, bool, bool, int]]:
    """(imported module, inside a function, under TYPE_CHECKING, line) of one module."""
    tree = ast.parse(MODULES[module].read_text())
    found = []

    def walk(node, in_fn, typing_only):
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                walk(ch, True, typing_only)
            elif isinstance(ch, ast.If) and _is_type_checking(ch):
                walk(ch, in_fn, True)
            elif isinstance(ch, (ast.Import, ast.ImportFrom)):
                found.extend((t, in_fn, typing_only, ch.lineno) for t in _targets(ch, module))
            else:
                walk(ch, in_fn, typing_only)
    walk(tree, False, False)
    return found


IMPORTS = {m: _imports(m) for m in MODULES}


def _ours(target: str) -> str | None:
    """The module of this tree that an import target names (a package counts as its
    __init__), or None for a third-party or standard module."""
    parts = target.split(".")
    while parts:
        name = ".".join(parts)
        if name in MODULES:
            return name
        parts.pop()
    return None


def _rank(module: str) -> int | None:
    """Layer of a kinorrt module: 0 the top level, 1.. the packages of LAYERS."""
    if module in TOP_LEVEL:
        return 0
    if module == FACADE:
        return 1 + LAYERS.index("steering")
    parts = module.split(".")
    if parts[0] == "kinorrt" and len(parts) >= 2 and parts[1] in LAYERS:
        return 1 + LAYERS.index(parts[1])
    return None


def _package(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "kinorrt" and len(parts) > 2 else module


def test_every_runtime_module_has_a_layer():
    missing = [m for m in MODULES if _runtime(m) and _rank(m) is None]
    assert not missing, f"modules outside the layers of docs/ARCHITECTURE.md: {missing}"


def test_packages_import_downwards_only():
    bad = []
    for mod, imports in IMPORTS.items():
        if not _runtime(mod) or mod == FACADE:
            continue
        for target, _, _, line in imports:
            dep = _ours(target)
            if dep is None or (mod, dep) in KNOWN:
                continue
            if _gen(dep):
                bad.append(f"{mod}:{line} imports the generator {dep}")
                continue
            same = _package(mod) == _package(dep) and _rank(mod) != 0
            if not same and _rank(dep) >= _rank(mod) and not (_rank(mod) == _rank(dep) == 0):
                bad.append(f"{mod}:{line} imports {dep} (layer {_rank(dep)} >= {_rank(mod)})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_codegen_uses_only_the_artifact_side_of_the_runtime():
    bad = []
    for mod, imports in IMPORTS.items():
        if not _gen(mod):
            continue
        allowed = CODEGEN_CLI_MAY_USE if mod in (GEN + ".cli", GEN + ".api") else CODEGEN_MAY_USE
        for target, _, _, line in imports:
            dep = _ours(target)
            if dep is not None and _runtime(dep) and dep not in allowed:
                bad.append(f"{mod}:{line} imports {dep}")
    assert not bad, "codegen may use only " + str(sorted(CODEGEN_MAY_USE)) + ":\n" + \
        "\n".join(bad)


def test_runtime_never_names_sympy():
    bad = [f"{mod}:{line}" for mod, imports in IMPORTS.items() if _runtime(mod)
           for target, _, _, line in imports if target.split(".")[0] == "sympy"]
    assert not bad


def test_no_import_cycles():
    graph = {m: set() for m in MODULES}
    for mod, imports in IMPORTS.items():
        for target, _, typing_only, _ in imports:
            dep = _ours(target)
            if dep is not None and dep != mod and not typing_only and (mod, dep) not in KNOWN:
                graph[mod].add(dep)
    cycles, state, stack = [], {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2
    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_function_level_imports_only_where_allowed():
    bad = []
    for mod, imports in IMPORTS.items():
        for target, in_fn, _, line in imports:
            if not in_fn:
                continue
            dep = _ours(target) or target
            if (mod, dep) in LAZY or (mod, dep) in KNOWN or (mod, target) in LAZY:
                continue
            bad.append(f"{mod}:{line} imports {target} inside a function")
    assert not bad, "imports inside functions (move them to the top, or say why in LAZY):\n" \
        + "\n".join(bad)


def test_allow_lists_name_real_imports():
    """Every LAZY and KNOWN entry is an import that exists, so the lists cannot go stale."""
    seen = {(mod, _ours(t) or t) for mod, imports in IMPORTS.items() for t, *_ in imports}
    seen |= {(mod, t) for mod, imports in IMPORTS.items() for t, *_ in imports}
    stale = sorted((set(LAZY) | KNOWN) - seen)
    assert not stale, f"allow-list entries with no such import (remove them): {stale}"


def test_checker_sees_a_planted_violation(tmp_path, monkeypatch):
    """The walker finds imports inside functions, under TYPE_CHECKING and relative ones."""
    f = tmp_path / "m.py"
    f.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import kinorrt.cli\n"
                 "def g():\n    from kinorrt.world import geometry\n")
    monkeypatch.setitem(MODULES, "kinorrt.errors_probe", f)
    found = _imports("kinorrt.errors_probe")
    assert ("kinorrt.cli", False, True, 3) in found
    assert ("kinorrt.world.geometry", True, False, 5) in found


def test_importing_the_runtime_loads_no_generator():
    """Every kinorrt module imported in a fresh process: neither sympy nor codegen loads."""
    runtime = sorted(m for m in MODULES if _runtime(m))
    code = ("import importlib, sys\n"
            f"for m in {runtime!r}:\n    importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'sympy' "
            "or m.startswith('kinorrt.codegen')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]", out.stdout
