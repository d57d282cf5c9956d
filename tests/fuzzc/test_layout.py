"""The package layout stays true: each stage imports only the stages below it, with no circles.

Stages, bottom to top: the shared vocabulary (`fuzzc/*.py`), language, compiler, then interop and
learning side by side (neither imports the other), the API facade, agents, and the command layer,
the one stage that may import everything.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# Where each stage's sources live in the repository.
ROOTS = {"fuzzc": REPO / "fuzzc", "fuzzc.agents": REPO / "agents"}

CORE = "core"
ALLOWED: dict[str, set[str]] = {
    CORE: {CORE},
    "language": {CORE, "language"},
    "compiler": {CORE, "language", "compiler"},
    "interop": {CORE, "language", "compiler", "interop"},
    "learning": {CORE, "language", "compiler", "learning"},
    "analysis": {CORE, "language", "compiler", "analysis"},
    "api": {CORE, "language", "compiler", "interop", "learning", "analysis", "api"},
    "agents": {CORE, "language", "compiler", "interop", "learning", "analysis", "api", "agents"},
    "commands": {
        CORE,
        "language",
        "compiler",
        "interop",
        "learning",
        "analysis",
        "api",
        "agents",
        "commands",
    },
}


def stage(module: str) -> str:
    parts = module.split(".")
    if parts[:2] == ["fuzzc", "agents"]:
        return "agents"
    if module == "fuzzc.cli" or parts[:2] == ["fuzzc", "commands"]:
        return "commands"
    if module == "fuzzc.api":
        return "api"
    if len(parts) > 1 and parts[1] in ("language", "compiler", "interop", "learning", "analysis"):
        return parts[1]
    return CORE


def modules() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for prefix, root in ROOTS.items():
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([prefix, *parts])] = path
    return found


def imports(module: str, path: Path, known: dict[str, Path]) -> set[str]:
    """Every fuzzc module this file imports, at the top or inside a function."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            # `from fuzzc.language import parser` imports the submodule parser.
            names = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names
            ]
        else:
            continue
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
    return found


def graph() -> dict[str, set[str]]:
    known = modules()
    return {module: imports(module, path, known) for module, path in known.items()}


def test_the_stages_are_where_the_layout_says() -> None:
    known = modules()
    for name in ("fuzzc.language.parser", "fuzzc.compiler.compile", "fuzzc.learning.fit"):
        assert name in known
    assert "fuzzc.interop.conform" in known and "fuzzc.agents.envs.navigation" in known
    assert {stage(m) for m in known} == set(ALLOWED)


def test_no_stage_imports_a_stage_above_it() -> None:
    upward = [
        f"{module} ({stage(module)}) imports {target} ({stage(target)})"
        for module, targets in graph().items()
        for target in sorted(targets)
        if stage(target) not in ALLOWED[stage(module)]
    ]
    assert not upward, "\n".join(upward)


def test_no_import_circles() -> None:
    edges = graph()
    circles: list[list[str]] = []
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        path.append(module)
        for target in sorted(edges[module]):
            if state.get(target) == 1:
                circles.append([*path[path.index(target) :], target])
            elif target not in state:
                visit(target)
        path.pop()
        state[module] = 2

    for module in sorted(edges):
        if module not in state:
            visit(module)
    assert not circles, "\n".join(" -> ".join(c) for c in circles)


def test_the_checker_catches_an_upward_import(tmp_path: Path) -> None:
    # The test above must be able to fail: a language module importing the compiler is caught.
    fake = tmp_path / "check.py"
    fake.write_text("from fuzzc.compiler.compile import compile_system\n", encoding="utf-8")
    targets = imports("fuzzc.language.check", fake, modules())
    assert targets == {"fuzzc.compiler.compile"}
    assert stage("fuzzc.compiler.compile") not in ALLOWED[stage("fuzzc.language.check")]


@pytest.mark.skipif(
    sys.version_info < (3, 11), reason="tomllib is in the standard library from 3.11"
)
def test_every_package_is_installed() -> None:
    import tomllib

    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    listed = set(config["setuptools"]["packages"])
    packages = {m for m, p in modules().items() if p.name == "__init__.py"}
    assert listed == packages
    assert config["setuptools"]["package-dir"] == {"fuzzc.agents": "agents"}


def test_the_api_lists_what_it_offers_and_imports_lazily() -> None:
    import subprocess

    code = (
        "import sys, fuzzc.api as api; "
        "assert 'torch' not in sys.modules, 'import fuzzc.api pulled in torch'; "
        "missing = [n for n in api.__all__ if getattr(api, n, None) is None]; "
        "assert not missing, missing"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)
