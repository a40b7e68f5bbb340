"""The boundary between world, agent and evaluation (README, "Architecture").

The agent (map, predictor, planner, frontier goals, and what they build on) never
imports the world (scene loading, depth rendering, start placement, ground truth), the
evaluation (coverage, clearance, reconstruction quality) or the application that
composes them; and no module imports another module's private name.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "volexplore"

#: The agent's side: what an agent is made of, and what that builds on.
AGENT = ["agent", "tsdf", "predictor", "planner", "planners", "frontier", "nbv", "information", "robot", "sensors",
         "se3", "config",
         "errors", "kernels", "kernels.voxels", "kernels.queries", "kernels.integration", "kernels.prediction"]
#: The world, the evaluation and the application: none of them on the agent's side.
WORLD = ["world", "scene", "demo_sequence"]
EVALUATION = ["coverage", "evaluation", "mapping"]
APPLICATION = ["explorer", "runner", "reproduce", "cli", "sequence_cli", "sweep", "compare"]


def module_path(name: str) -> Path:
    path = PACKAGE.joinpath(*name.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def imports_of(name: str) -> list[tuple[str, list[str]]]:
    """The package modules ``name`` imports (at any depth of its code: a function's
    deferred import counts), each with the names it takes from it."""
    tree = ast.parse(module_path(name).read_text())
    package = name.split(".")[:-1] if not module_path(name).name == "__init__.py" else name.split(".")
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = base + (node.module.split(".") if node.module else [])
            elif node.module and node.module.split(".")[0] == "volexplore":
                target = node.module.split(".")[1:]
            else:
                continue
            names = [a.name for a in node.names]
            # ``from . import x`` / ``from .kernels import voxels``: submodules
            subs = [n for n in names if module_path(".".join(target + [n])).exists()]
            if target:
                found.append((".".join(target), [n for n in names if n not in subs]))
            found += [(".".join(target + [n]), []) for n in subs]
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "volexplore" and len(parts) > 1:
                    found.append((".".join(parts[1:]), []))
    return found


def closure(name: str) -> set[str]:
    seen, todo = set(), [name]
    while todo:
        mod = todo.pop()
        if mod in seen:
            continue
        seen.add(mod)
        todo += [m for m, _ in imports_of(mod)]
        if "." in mod:  # importing a submodule runs its package's __init__
            todo.append(mod.rsplit(".", 1)[0])
    return seen - {name}


def all_modules() -> list[str]:
    return sorted(".".join(p.relative_to(PACKAGE).with_suffix("").parts).removesuffix(".__init__")
                  for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def test_the_module_lists_name_real_modules():
    for name in AGENT + WORLD + EVALUATION + APPLICATION:
        assert module_path(name).is_file(), name


@pytest.mark.parametrize("name", AGENT)
def test_no_agent_module_imports_the_world_the_evaluation_or_the_application(name):
    """Transitively, through every import statement of the source (deferred ones too)."""
    bad = closure(name) & set(WORLD + EVALUATION + APPLICATION)
    assert not bad, f"volexplore.{name} imports {sorted(bad)}: the agent must not know the world"


def test_the_check_catches_a_planner_that_imports_the_scene(tmp_path, monkeypatch):
    """The check above fails for ``from .scene import Scene`` added to planner.py."""
    original = module_path("planner").read_text()
    real = Path.read_text

    def patched(self, *args, **kwargs):
        if self == module_path("planner"):
            return original + "\nfrom .scene import Scene\n"
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", patched)
    assert "scene" in closure("planner") and "scene" in closure("agent")


def test_importing_the_agent_loads_no_world_module():
    """At run time too: in a fresh interpreter, importing the agent's modules loads no
    module of the world, the evaluation or the application."""
    code = ("import sys\n" + "".join(f"import volexplore.{m}\n" for m in AGENT)
            + "print(' '.join(sorted(m for m in sys.modules if m.startswith('volexplore'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=PACKAGE.parent).stdout.split()
    bad = {m for m in out} & {f"volexplore.{m}" for m in WORLD + EVALUATION + APPLICATION}
    assert not bad, f"importing the agent loaded {sorted(bad)}"


def test_no_module_imports_a_private_name_of_another():
    offenders = []
    for name in all_modules():
        for target, names in imports_of(name):
            offenders += [f"{name}: from {target} import {n}" for n in names if n.startswith("_")]
    assert not offenders, offenders


def test_config_imports_nothing_of_the_algorithm():
    assert closure("config") <= {"errors"}


def test_every_subpackage_is_installed():
    """pyproject.toml lists each package explicitly: a new subpackage must be added there."""
    text = (PACKAGE.parent / "pyproject.toml").read_text()
    for init in PACKAGE.rglob("__init__.py"):
        name = ".".join(init.parent.relative_to(PACKAGE.parent).parts)
        assert f'"{name}"' in text, f"{name} is missing from [tool.setuptools] packages"
