"""The folder layout is the architecture: each layer imports only the layers before it.

plant → design → model → certificate → simulation → result → render → cli, on top of a small
foundation (errors, checks, number formatting, JSON conversion, interval arithmetic, progress,
budgets). The plant (its coefficient formulas, lumped disturbance and right-hand side) sits
below the design layer because the loader's bandwidth map needs b0. The
package itself (``import pamcert``) is the public API, a lazy facade over the layers that the
command line uses; ``pamcert.sweep`` (design-space sweeps and tuning on Dask) is built on that
public API and used by the command line. The test reads every
module's import statements (also those inside functions, which are lazy imports, not
exemptions) and fails on an import of a later layer.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pamcert"

LAYERS = ("foundation", "plant", "design", "model", "certificate", "simulation", "result",
          "render", "api", "sweep", "cli")
FOUNDATION = {"pamcert._version", "pamcert.errors", "pamcert.checks", "pamcert.jsonutil",
              "pamcert.formatting", "pamcert.intervals", "pamcert.progress", "pamcert.budget",
              "pamcert.workers"}
RESULT = {"pamcert.result", "pamcert.pipeline", "pamcert.comparison"}


def layer_of(module: str) -> str:
    """The layer of a dotted module name inside the package."""
    if module in FOUNDATION:
        return "foundation"
    if module == "pamcert":  # the public API: a lazy facade over every layer, for the CLI
        return "api"
    if module in RESULT:
        return "result"
    if module == "pamcert.model":
        return "model"
    if module == "pamcert.plant":
        return "plant"
    if module == "pamcert.__main__":
        return "cli"
    part = module.split(".")[1]
    if part in LAYERS:
        return part
    raise AssertionError(f"module {module} belongs to no layer: add it to the layer table")


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, name: str, *, is_package: bool = False) -> set[str]:
    """The package modules that ``source`` (the text of module ``name``) imports."""
    tree = ast.parse(source)
    package = name if is_package else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "pamcert"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "pamcert":
                continue
            # "from pamcert.x import y" may import the submodule pamcert.x.y
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.add(sub if (PACKAGE.parent / sub.replace(".", "/")).with_suffix(".py")
                        .exists() or (PACKAGE.parent / sub.replace(".", "/")).is_dir() else mod)
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))


def later_imports(source: str, name: str, *, is_package: bool = False) -> list[str]:
    mine = LAYERS.index(layer_of(name))
    return sorted(m for m in imported_modules(source, name, is_package=is_package)
                  if LAYERS.index(layer_of(m)) > mine)


def test_every_module_has_a_layer():
    for path in MODULES:
        layer_of(module_name(path))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_only_earlier_layers(path):
    name = module_name(path)
    later = later_imports(path.read_text(encoding="utf-8"), name,
                          is_package=path.name == "__init__.py")
    assert not later, f"{name} ({layer_of(name)}) imports a later layer: {later}"


def test_the_rule_can_fail():
    # a lazy import inside a function counts; so does a relative import
    lazy = "def f():\n    from pamcert.simulation import run\n"
    assert later_imports(lazy, "pamcert.model") == ["pamcert.simulation.run"]
    relative = "from ..render import console\n"
    assert later_imports(relative, "pamcert.certificate.bound") == ["pamcert.render.console"]
    assert later_imports("from pamcert.model import Model\n", "pamcert.certificate.bound") == []
