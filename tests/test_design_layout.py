"""The shape of the design layer: its modules, its public names, its typed dataclasses.

Each module of pamcert.design has a docstring and ``__all__``; design modules import each
other only at module level (no cycles hidden in functions); every pydantic model is defined at
module level; the dataclasses a Design is made of have concrete field types; importing
pamcert.design does not import pydantic (``pamcert --help`` stays fast).
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import os
import subprocess
import sys
import typing
from pathlib import Path

import pytest

import pamcert.design
from pamcert.design import types
from pamcert.design.example import example_design_text

DESIGN = Path(pamcert.design.__file__).resolve().parent
MODULES = sorted(p.stem for p in DESIGN.glob("*.py") if p.stem != "__init__")


@pytest.mark.parametrize("name", ["__init__", *MODULES])
def test_module_has_docstring_and_all(name):
    tree = ast.parse((DESIGN / f"{name}.py").read_text(encoding="utf-8"))
    assert ast.get_docstring(tree), name
    module = importlib.import_module("pamcert.design" + ("" if name == "__init__" else f".{name}"))
    assert module.__all__, name
    for public in module.__all__:
        assert hasattr(module, public), (name, public)


@pytest.mark.parametrize("name", MODULES)
def test_design_modules_import_each_other_at_module_level(name):
    tree = ast.parse((DESIGN / f"{name}.py").read_text(encoding="utf-8"))
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                    "pamcert"
                ):
                    pytest.fail(f"{name}.py:{node.lineno}: import inside {fn.name}()")


def test_pydantic_models_are_module_level():
    from pydantic import BaseModel

    from pamcert.design import schema

    models = [v for v in vars(schema).values()
              if isinstance(v, type) and issubclass(v, BaseModel)]
    assert {m.__name__ for m in models} >= {"DesignFileModel", "ScenarioModel",
                                           "MonteCarloModel", "ReferenceModel"}
    for m in models:
        assert "<locals>" not in m.__qualname__, m


@pytest.mark.parametrize("cls", [types.Design, types.Scenario, types.MonteCarlo,
                                 types.Reference, types.AdrcGains, types.PdGains,
                                 types.Source, types.Constraints, types.MPCSettings])
def test_dataclass_fields_have_concrete_types(cls):
    hints = typing.get_type_hints(cls, vars(types))
    for f in dataclasses.fields(cls):
        text = str(hints[f.name])
        assert "Any" not in text, (cls.__name__, f.name, text)


def test_design_is_typed_with_scenarios_and_monte_carlo():
    hints = typing.get_type_hints(types.Design, vars(types))
    assert hints["scenarios"] == tuple[types.Scenario, ...]
    assert hints["monte_carlo"] == types.MonteCarlo | None


def test_scenario_names_are_the_types():
    from pamcert.design import scenario

    assert scenario.Scenario is types.Scenario is pamcert.design.Scenario
    assert scenario.MonteCarlo is types.MonteCarlo is pamcert.design.MonteCarlo


def test_import_does_not_load_pydantic():
    code = ("import sys, pamcert.design; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pydantic', 'pydantic_core', 'pint', 'tomllib') "
            "or m in ('pamcert.design.loader', 'pamcert.design.schema')))")
    env = {**os.environ, "PYTHONPATH": str(DESIGN.parents[1])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env).stdout
    assert out.strip() == "[]"


def test_package_exports_the_loader_lazily():
    from pamcert.design import loader, schema

    assert pamcert.design.load_design is loader.load_design
    assert pamcert.design.parse_design_text is loader.parse_design_text
    assert pamcert.design.design_json_schema is schema.design_json_schema
    with pytest.raises(AttributeError):
        pamcert.design.no_such_name  # noqa: B018


def test_parse_design_names_the_source():
    d = pamcert.design.parse_design(example_design_text(), name="x.toml")
    assert d.source.path == "x.toml"
    same = pamcert.design.parse_design_text(example_design_text(), path="x.toml")
    assert d.source == same.source
    assert pamcert.design.parse_design(example_design_text()).source.path == "<string>"


def test_example_is_packaged_and_valid():
    text = example_design_text()
    assert (DESIGN / "example.toml").read_text(encoding="utf-8") == text
    from pamcert.design import loader

    assert loader.EXAMPLE_DESIGN == text  # the old name, for the importers that use it
    d = pamcert.design.parse_design(text, name="example.toml")
    assert d.name == "bandwidth-example" and [s.name for s in d.scenarios] == ["step-8deg"]
    assert d.monte_carlo is not None and d.monte_carlo.scenario == "step-8deg"


def test_init_writes_a_design_that_check_certifies(tmp_path, capsys):
    """`pamcert init` then `pamcert check` (full, with the scenario and Monte Carlo): exit 0.
    Every key of the file carries a comment (on its line or in the block above it)."""
    from pamcert.cli.app import main

    path = tmp_path / "gains.toml"
    assert main(["init", str(path)]) == 0
    capsys.readouterr()
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith('CERTIFIED  design "bandwidth-example"') and "certificate only" not in out
    lines = path.read_text(encoding="utf-8").splitlines()
    uncommented = [ln for ln in lines if "=" in ln and not ln.lstrip().startswith("#")
                   and "#" not in ln]
    assert uncommented == []


def test_scenario_to_dict_with_partial_adrc_gains():
    core = example_design_text().split("\n# Closed-loop scenarios")[0] + "\n"
    d = pamcert.design.parse_design(core + """
[[scenario]]
name = "a"
duration = "1 s"
reference = { kind = "step", value = "1 deg" }
controllers = ["adrc"]
adrc = { k = [130, 10] }
""")
    (s,) = d.scenarios
    assert s.adrc == types.AdrcGains(k=(130.0, 10.0), beta=None)
    assert s.to_dict()["adrc"] == {"k": [130.0, 10.0], "beta": None}
