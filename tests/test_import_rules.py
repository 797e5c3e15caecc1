"""The import rules of docs/architecture.md ("Modules, imports and errors").

A *stage module* implements one verb (the modules of ``uwpose.cli.VERBS``; a stage
package such as ``uwpose.ingest`` with all its submodules); ``uwpose.cli`` sits above
them; every other module is a *contract module* that the stages share. The rules:

- a stage module imports no other stage module, and not the cli;
- a contract module imports no stage module, and not the cli;
- no module imports a private name (``_name``) of another uwpose module, by
  ``from M import _name`` or as an attribute ``M._name`` of a module it imported.

Imports are read with ``ast`` from the source: module-level ones and those inside
functions (the verbs import lazily), relative ones, and module names given to
importlib as strings. Names of third-party modules are not checked by these rules.

*Runtime modules* (``RUNTIME``) are what ``uwpose --help`` and ``uwpose predict`` on an
ONNX export load: at module level they import only the standard library, the base
install's packages (pyproject.toml ``dependencies``) and other runtime modules; the
training stack (``uwpose[train]``) only inside functions or under ``TYPE_CHECKING``.
tests/test_runtime.py runs them with the training stack blocked.
"""

from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from test_dvc_deps import MODULE_NAME, PACKAGE, SRC, import_base, module_file
from uwpose import cli

CLI = "uwpose.cli"

# The verbs, in the order of docs/architecture.md; each a module or a package.
STAGES = (
    "uwpose.generate",
    "uwpose.ingest",
    "uwpose.augment",
    "uwpose.synthesize",
    "uwpose.normalise",
    "uwpose.baselines_stage",
    "uwpose.train",
    "uwpose.evaluate",
    "uwpose.report",
    "uwpose.compare",
    "uwpose.turbidity",
    "uwpose.fuse_stage",
    "uwpose.novel_views",
    "uwpose.predict",
    "uwpose.export",
)
# What the stages share (a package with all its submodules). docs/architecture.md says
# why each is shared; a new module goes into one of the two lists.
CONTRACTS = (
    "uwpose",  # the package: __version__ and the lazy uwpose.load
    "uwpose.atomic",
    "uwpose.baseline_format",
    "uwpose.baselines",
    "uwpose.calibration",  # predicted uncertainty: columns and metrics
    "uwpose.checkpoint",
    "uwpose.config",
    "uwpose.data",
    "uwpose.dataset",
    "uwpose.entry",
    "uwpose.errors",
    "uwpose.export_format",
    "uwpose.extras",
    "uwpose.fusion",  # the filter library: the fuse stage and predict --fuse share it
    "uwpose.geometry",
    "uwpose.hydra_callbacks",
    "uwpose.image_quality",
    "uwpose.inference",
    "uwpose.log",
    "uwpose.machine",  # the processor kind: train (precision auto) and every benchmark
    "uwpose.markdown",
    "uwpose.metrics",
    "uwpose.mlflow_model",
    "uwpose.models",
    "uwpose.normalised",
    "uwpose.plots",
    "uwpose.pose_bag",
    "uwpose.rosbag_io",
    "uwpose.rundir",
    "uwpose.sensor_bag",  # a bag's IMU, pressure, DVL and /tf_static for predict --fuse
    "uwpose.synth",
    "uwpose.tracking",
    "uwpose.trajectory_io",
)


# Loaded by `uwpose --help` (the cli imports every argparse verb's module to register it)
# and by `uwpose predict` / `uwpose.load` on an ONNX export; closed under module-level
# imports (test_the_runtime_modules_are_closed_under_their_imports).
RUNTIME = (
    "uwpose",
    "uwpose.atomic",
    "uwpose.augment",
    "uwpose.baseline_format",
    "uwpose.baselines",
    "uwpose.baselines_stage",
    "uwpose.calibration",
    "uwpose.checkpoint",
    "uwpose.cli",
    "uwpose.compare",
    "uwpose.config",
    "uwpose.dataset",
    "uwpose.entry",
    "uwpose.errors",
    "uwpose.export",
    "uwpose.export_format",
    "uwpose.extras",
    "uwpose.fuse_stage",
    "uwpose.fusion",  # numpy and scipy only: the filter runs on the vehicle install
    "uwpose.fusion.ekf",
    "uwpose.fusion.filter",
    "uwpose.fusion.online",
    "uwpose.fusion.settings",
    "uwpose.fusion.smoother",
    "uwpose.fusion.so3",
    "uwpose.fusion.streams",
    "uwpose.generate",
    "uwpose.geometry",
    "uwpose.image_quality",
    "uwpose.inference",
    "uwpose.ingest",
    "uwpose.ingest.formats",
    "uwpose.log",
    "uwpose.machine",  # the processor kind: train (precision auto) and every benchmark
    "uwpose.markdown",
    "uwpose.normalise",
    "uwpose.normalised",
    "uwpose.novel_views",
    "uwpose.pose_bag",
    "uwpose.predict",
    "uwpose.report",
    "uwpose.rosbag_io",
    "uwpose.sensor_bag",
    "uwpose.synthesize",
    "uwpose.tracking",
    "uwpose.trajectory_io",
    "uwpose.turbidity",
)
# What predict runs beside its own module (imported inside its functions).
PREDICT_PATH = (
    "uwpose.predict", "uwpose.inference", "uwpose.pose_bag", "uwpose.rosbag_io",
    "uwpose.trajectory_io", "uwpose.sensor_bag", "uwpose.fusion",
)  # fmt: skip
# pyproject.toml's base dependencies -> the module each installs.
BASE_IMPORTS = {
    "numpy": "numpy",
    "opencv-python-headless": "cv2",
    "onnxruntime": "onnxruntime",
    "rosbags": "rosbags",
    "rosbags-image": "rosbags",  # its module is rosbags.image
    "scipy": "scipy",
    "pyyaml": "yaml",
    "tqdm": "tqdm",
}


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def all_modules() -> list[str]:
    return sorted(module_name(p) for p in (SRC / PACKAGE).rglob("*.py"))


def _owner(module: str, names: tuple[str, ...]) -> str | None:
    """The entry of ``names`` that is ``module`` or a package holding it (longest)."""
    found = [n for n in names if module == n or module.startswith(f"{n}.")]
    return max(found, key=len) if found else None


def stage_of(module: str) -> str | None:
    return _owner(module, STAGES)


def kind(module: str) -> str | None:
    if module == CLI:
        return "cli"
    if stage_of(module):
        return "stage"
    # "uwpose" itself matches every name: only the package's own __init__ counts for it.
    if module == PACKAGE or _owner(module, CONTRACTS[1:]):
        return "contract"
    return None


@dataclass(frozen=True)
class Import:
    module: str  # the uwpose module imported, or the one a name is taken from
    name: str | None  # ``from module import name`` / ``module.name``; None: the module
    line: int


def _longest_module(dotted: str) -> tuple[str, str | None] | None:
    """`uwpose.plots._save` -> (`uwpose.plots`, `_save`): the module part and the next name."""
    parts = dotted.split(".")
    for end in range(len(parts), 0, -1):
        if module_file(name := ".".join(parts[:end])):
            return name, parts[end] if end < len(parts) else None
    return None


def _dotted(node: ast.expr) -> str | None:
    names = []
    while isinstance(node, ast.Attribute):
        names.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(names)])


def imports(source: str, module: str, is_package: bool = False) -> list[Import]:
    """The uwpose imports of ``source`` (the text of ``module``), wherever they are."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    bound: dict[str, str] = {}  # local name -> the uwpose module it is bound to
    found: list[Import] = []
    nodes = list(ast.walk(tree))
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append(Import(alias.name, None, node.lineno))
                if alias.asname:
                    bound[alias.asname] = alias.name
                else:  # `import a.b` binds a
                    bound[alias.name.split(".")[0]] = alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            base = import_base(node, package)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if module_file(sub):  # `from pkg import sub`: the submodule
                    found.append(Import(sub, None, node.lineno))
                    bound[alias.asname or alias.name] = sub
                else:
                    found.append(Import(base, alias.name, node.lineno))
        elif (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and MODULE_NAME.fullmatch(node.value)  # a module name as data, for importlib
            and module_file(node.value)
        ):
            found.append(Import(node.value, None, node.lineno))
    for node in nodes:  # `plots._save(...)` after `from uwpose import plots`
        if isinstance(node, ast.Attribute):
            dotted = _dotted(node)
            head = dotted.split(".")[0] if dotted else None
            if head in bound:
                resolved = _longest_module(bound[head] + dotted[len(head) :])
                if resolved and resolved[1] is not None:
                    found.append(Import(resolved[0], resolved[1], node.lineno))
    own = [i for i in found if i.module == PACKAGE or i.module.startswith(f"{PACKAGE}.")]
    return list(dict.fromkeys(own))  # a chain `a.b._c` is seen once per attribute


def _private(name: str | None) -> bool:
    dunder = bool(name) and name.startswith("__") and name.endswith("__")
    return bool(name) and name.startswith("_") and not dunder


def violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """What ``source``, the text of ``module``, breaks of the rules, one line each."""
    problems = []
    mine = kind(module)
    for imp in imports(source, module, is_package):
        where = f"{module}:{imp.line}"
        target = imp.module
        if _private(imp.name) and target != module:
            problems.append(f"{where}: imports the private name {imp.name} of {target}")
        if target == CLI and mine != "cli":
            problems.append(f"{where}: imports {CLI}, which sits above every stage")
        target_stage = stage_of(target)
        if mine == "stage" and target_stage and target_stage != stage_of(module):
            problems.append(f"{where}: stage {stage_of(module)} imports stage {target_stage}")
        if mine == "contract" and target_stage:
            problems.append(f"{where}: contract module imports stage {target_stage}")
    return list(dict.fromkeys(problems))  # `from m import a, b`: one line for m


def _source(module: str) -> tuple[str, bool]:
    path = module_file(module)
    assert path is not None, module
    return path.read_text(encoding="utf-8"), path.name == "__init__.py"


def test_stages_are_the_cli_verbs() -> None:
    assert set(STAGES) == set(cli.VERBS.values())


def test_every_module_is_a_stage_the_cli_or_a_contract() -> None:
    unknown = [m for m in all_modules() if kind(m) is None]
    assert not unknown, f"add these to STAGES or CONTRACTS (and docs/architecture.md): {unknown}"
    for name in (*STAGES, *CONTRACTS, CLI):
        assert module_file(name), f"{name}: no such module"


@pytest.mark.parametrize("module", all_modules())
def test_module_keeps_the_import_rules(module: str) -> None:
    source, is_package = _source(module)
    problems = violations(module, source, is_package)
    assert not problems, "\n".join(problems)


# --- the checker itself ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("module", "source", "expected"),
    [
        # A stage importing another stage, at module level and inside a function.
        ("uwpose.predict", "from uwpose.evaluate import write_tum\n", "stage uwpose.evaluate"),
        ("uwpose.export", "def f():\n    from uwpose import evaluate\n", "stage uwpose.evaluate"),
        ("uwpose.export", "import uwpose.evaluate as ev\n", "stage uwpose.evaluate"),
        # A submodule of a stage package is that stage.
        (
            "uwpose.predict",
            "def f():\n    from uwpose.ingest.formats.rosbag import find_bags\n",
            "stage uwpose.ingest",
        ),
        # Relative, from inside a stage package.
        ("uwpose.ingest.formats.rosbag", "from ...normalise import x\n", "stage uwpose.normalise"),
        # By name, through importlib.
        (
            "uwpose.report",
            "import importlib\nimportlib.import_module('uwpose.train')\n",
            "stage uwpose.train",
        ),
        # The cli, from a stage and from a contract module.
        ("uwpose.train", "from uwpose.cli import VERBS\n", "imports uwpose.cli"),
        ("uwpose.entry", "def f():\n    import uwpose.cli\n", "imports uwpose.cli"),
        # A contract module importing a stage.
        ("uwpose.data.module", "from uwpose.normalise import x\n", "contract module imports"),
        ("uwpose.inference", "def f():\n    from uwpose.export import y\n", "contract module"),
        # Private names, imported or used as an attribute of an imported module.
        ("uwpose.turbidity", "def f():\n    from uwpose.plots import _save\n", "name _save"),
        (
            "uwpose.turbidity",
            "from uwpose import plots\n\ndef f(fig):\n    plots._save(fig, 'a', 1)\n",
            "private name _save",
        ),
        (
            "uwpose.synth.mesh",
            "import uwpose.synth.scene as scene\nv = scene._vec\n",
            "private name _vec",
        ),
    ],
)
def test_checker_reports_a_broken_rule(module: str, source: str, expected: str) -> None:
    problems = violations(module, source)
    assert problems, f"no violation found in {source!r}"
    assert any(expected in p for p in problems), problems


def test_checker_accepts_what_the_rules_allow() -> None:
    allowed = {
        # Contract modules, from a stage or a contract module, at any depth.
        "uwpose.export": "from uwpose.checkpoint import load_model\nfrom uwpose import plots",
        "uwpose.predict": "def f():\n    from uwpose.rosbag_io import open_bag\n",
        "uwpose.inference": "from uwpose.normalised import resize_square\n",
        "uwpose.generate": "from uwpose import __version__\n",  # a dunder is not private
        # A stage package's own modules, absolute and relative.
        "uwpose.ingest.pipeline": "from uwpose.ingest import splits\nfrom .formats import x\n",
        # A module's own private names and third-party ones are not checked.
        "uwpose.plots": "from uwpose.plots import _save\n",
        "uwpose.checkpoint": "import numpy as np\nx = np._core\n",
        # The cli above the stages imports them by name.
        "uwpose.cli": "VERBS = {'train': 'uwpose.train'}\nfrom uwpose import entry\n",
    }
    for module, source in allowed.items():
        assert violations(module, source) == [], (module, violations(module, source))


# -- runtime modules: no training dependency at module level ------------------------------


def module_level_imports(source: str, module: str, is_package: bool = False) -> list[Import]:
    """Every import (uwpose or not) that runs when ``module`` is imported: outside
    functions and outside ``if TYPE_CHECKING:`` blocks; ``from M import x`` as M, or as
    the submodule M.x."""
    package = module if is_package else module.rpartition(".")[0]
    found: list[Import] = []

    def walk(statements: list[ast.stmt]) -> None:
        for node in statements:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                walk(node.orelse)
                continue
            if isinstance(node, ast.Import):
                found.extend(Import(alias.name, None, node.lineno) for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module != "__future__":
                base = import_base(node, package)
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    found.append(Import(sub if module_file(sub) else base, None, node.lineno))
            for field in ("body", "orelse", "finalbody"):
                walk(getattr(node, field, []) if not isinstance(node, ast.expr) else [])
            for handler in getattr(node, "handlers", []):
                walk(handler.body)

    walk(ast.parse(source).body)
    return found


def runtime_violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """Module-level imports of ``module`` that a base install may lack, one line each."""
    allowed = set(BASE_IMPORTS.values()) | set(sys.stdlib_module_names)
    problems = []
    for imp in module_level_imports(source, module, is_package):
        top = imp.module.partition(".")[0]
        if top == PACKAGE:
            if imp.module not in RUNTIME:
                problems.append(f"{module}:{imp.line}: imports {imp.module}, not a runtime module")
        elif top not in allowed:
            problems.append(
                f"{module}:{imp.line}: imports {imp.module} at module level; the base install "
                "has no such package (import it inside the function that needs it)"
            )
    return problems


@pytest.mark.parametrize("module", RUNTIME)
def test_runtime_module_imports_no_training_dependency_at_module_level(module: str) -> None:
    source, is_package = _source(module)
    problems = runtime_violations(module, source, is_package)
    assert not problems, "\n".join(problems)


def test_the_runtime_modules_are_what_help_and_predict_load() -> None:
    verbs = {m for verb, m in cli.VERBS.items() if verb not in cli.HYDRA_VERBS}
    needed = {CLI, *verbs, *PREDICT_PATH}
    assert needed <= set(RUNTIME), sorted(needed - set(RUNTIME))
    for module in RUNTIME:  # a package runs before its modules
        parents = {module.rsplit(".", n)[0] for n in range(1, module.count(".") + 1)}
        assert parents <= set(RUNTIME), (module, sorted(parents - set(RUNTIME)))


def test_the_base_imports_are_pyproject_base_dependencies() -> None:
    tomllib = pytest.importorskip("tomllib")  # 3.11+: the tests' interpreter
    project = tomllib.loads((SRC.parent / "pyproject.toml").read_text(encoding="utf-8"))
    names = {re.split(r"[\s<>=!~;\[]", dep, maxsplit=1)[0].lower() for dep in
             project["project"]["dependencies"]}  # fmt: skip
    assert names == set(BASE_IMPORTS)
    assert project["project"]["optional-dependencies"]["runtime"] == []  # the base set


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("import torch\n", "imports torch at module level"),
        ("from lightning.pytorch import Trainer\n", "imports lightning.pytorch at module"),
        ("try:\n    import mlflow\nexcept ImportError:\n    pass\n", "imports mlflow"),
        ("class A:\n    from omegaconf import OmegaConf\n", "imports omegaconf"),
        ("from uwpose.models import PoseRegressor\n", "uwpose.models, not a runtime module"),
        ("from uwpose import plots\n", "imports uwpose.plots, not a runtime module"),
    ],
)
def test_runtime_checker_reports_a_module_level_import(source: str, expected: str) -> None:
    problems = runtime_violations("uwpose.predict", source)
    assert any(expected in p for p in problems), problems


def test_runtime_checker_accepts_lazy_and_type_checking_imports() -> None:
    source = (
        "from typing import TYPE_CHECKING\nimport cv2, numpy, json\nfrom uwpose import errors\n"
        "if TYPE_CHECKING:\n    import torch\n"
        "def f():\n    import torch\n    from uwpose.models import PoseRegressor\n"
    )
    assert runtime_violations("uwpose.predict", source) == []
