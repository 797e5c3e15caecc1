"""The DVC files' deps cover the code and configs each stage runs, so `dvc repro` reruns it.

Checked: the main dvc.yaml and the studies' (studies/turbidity/dvc.yaml,
studies/novel_views/dvc.yaml), whose stages run in the project root (wdir ../..), so
their deps are relative to it.

For every stage, the `uwpose VERB` of its cmd names an entry module (uwpose.cli.VERBS);
the uwpose modules it imports, statically and transitively (imports inside functions
too: the verbs import lazily), and the conf/ files they read must each lie under one of
the stage's deps. A missing one means an edit there leaves the stage "up to date" with
stale outputs.
"""

from __future__ import annotations

import ast
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from uwpose import cli

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
CONF = ROOT / "conf"
PACKAGE = "uwpose"

# Modules not walked nor required: they cannot change a stage's outputs.
EXEMPT_MODULES = {
    # Argument parsing and dispatch, above the stages: no stage module imports it
    # (test_no_stage_module_imports_the_cli). Walking it would pull in every verb
    # through the VERBS table.
    "uwpose.cli",
}
# Imports (importer, imported) that never run in a stage.
EXEMPT_IMPORTS = {
    # uwpose.__getattr__ imports it only for `uwpose.load`, the library entry point
    # (onnxruntime / torch inference), which no stage uses.
    ("uwpose", "uwpose.inference"),
}
# uwpose.synth.settings helpers whose first argument is a conf/ subfolder they read.
CONF_HELPERS = {"conf_dir", "load_yaml", "available"}

MODULE_NAME = re.compile(rf"{PACKAGE}(\.\w+)+")
TARGET = re.compile(rf"^[\s-]*_target_:\s*({PACKAGE}(?:\.\w+)+)", re.MULTILINE)
VERB = re.compile(rf"(?:^|[\s;&|(]){PACKAGE}\s+(\w+)")
# Every DVC file of the project: the pipeline and the studies beside it.
DVC_FILES = [
    ROOT / "dvc.yaml",
    ROOT / "studies" / "turbidity" / "dvc.yaml",
    ROOT / "studies" / "novel_views" / "dvc.yaml",
]
STUDY = DVC_FILES[1]


@dataclass(frozen=True)
class Missing:
    stage: str
    path: str  # relative to the project root
    chain: str  # how the entry module reaches it

    def __str__(self) -> str:
        return f"stage {self.stage}: {self.path} is not in its deps (reached by {self.chain})"


def module_file(name: str) -> Path | None:
    base = SRC.joinpath(*name.split("."))
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def import_base(node: ast.ImportFrom, package: str) -> str:
    """The absolute module a `from X import ...` in ``package`` names (relative resolved)."""
    base = node.module or ""
    if not node.level:
        return base
    anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
    return f"{anchor}.{base}" if base else anchor


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _nodes(tree: ast.AST) -> Iterator[ast.AST]:
    """Every node, less `if TYPE_CHECKING:` bodies (never run)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
        else:
            stack.extend(ast.iter_child_nodes(node))


def _target_module(dotted: str) -> str | None:
    """The module of a dotted object path (`uwpose.data.PoseDataModule` -> `uwpose.data`)."""
    parts = dotted.split(".")
    for end in range(len(parts), 0, -1):
        if module_file(name := ".".join(parts[:end])):
            return name
    return None


def _path_constants(node: ast.BinOp) -> tuple[ast.expr, list[str]]:
    """`a / "b" / "c"` -> (a, ["b", "c"]); stops at the first part that is not a str."""
    parts: list[str] = []
    while isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        right = node.right
        parts = (
            [right.value, *parts]
            if isinstance(right, ast.Constant) and isinstance(right.value, str)
            else []
        )
        node = node.left
    return node, parts


def _call_name(node: ast.expr) -> str | None:
    if isinstance(node, ast.Call):
        func = node.func
        return func.id if isinstance(func, ast.Name) else getattr(func, "attr", None)
    return None


def scan(name: str) -> tuple[list[tuple[str, int]], list[tuple[str, int]], list[tuple[str, int]]]:
    """A module's uwpose imports, conf/ paths read and Hydra config names, with lines."""
    path = module_file(name)
    assert path is not None, name
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    imports: list[tuple[str, int]] = []
    conf: list[tuple[str, int]] = []
    hydra_apps: list[tuple[str, int]] = []
    inner: set[int] = set()  # the `a / "b"` inside `a / "b" / "c"`: not a path of its own
    for node in _nodes(tree):
        if isinstance(node, ast.Import):
            imports += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = import_base(node, package)
            for alias in node.names:
                # `from pkg import sub` imports the submodule sub; otherwise pkg itself.
                sub = f"{base}.{alias.name}"
                imports.append((sub if module_file(sub) else base, node.lineno))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            # Module names as data, imported with importlib (the ingest format readers).
            if MODULE_NAME.fullmatch(node.value) and module_file(node.value):
                imports.append((node.value, node.lineno))
        elif isinstance(node, ast.BinOp) and id(node) not in inner:
            inner.update(id(left) for left in ast.walk(node.left) if isinstance(left, ast.BinOp))
            start, parts = _path_constants(node)
            if _call_name(start) == "config_dir":
                parts = ["conf", *parts]
            if parts[:1] == ["conf"] and len(parts) > 1:
                conf.append(("/".join(parts), node.lineno))
        elif isinstance(node, ast.Call):
            args = node.args
            if _call_name(node) in CONF_HELPERS and args and isinstance(args[0], ast.Constant):
                conf.append((f"conf/{args[0].value}", node.lineno))
            for keyword in node.keywords:
                if keyword.arg == "config_name" and isinstance(keyword.value, ast.Constant):
                    hydra_apps.append((keyword.value.value, node.lineno))
    own = [(m, line) for m, line in imports if m == PACKAGE or m.startswith(f"{PACKAGE}.")]
    return own, conf, hydra_apps


def _defaults(path: Path) -> list[Any]:
    return (yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("defaults") or []


def search_path(config_name: str) -> list[Path]:
    """Where a Hydra app's groups are looked up: its own folder conf/<app>/, then the
    folders its primary config adds with ``hydra.searchpath`` (conf/shared)."""
    primary = yaml.safe_load((CONF / config_name / f"{config_name}.yaml").read_text("utf-8"))
    extra = ((primary or {}).get("hydra") or {}).get("searchpath") or []
    return [CONF / config_name] + [
        Path(entry.removeprefix("file://").replace("${uwpose_config_dir:}", str(CONF)))
        for entry in extra
    ]


def hydra_configs(config_name: str) -> list[tuple[str, str]]:
    """conf/ paths a Hydra app composes: its primary config and its config group folders
    (every option: the stage's overrides pick them), as (path, why)."""
    primary = f"conf/{config_name}/{config_name}.yaml"
    found = [(primary, "primary config")]
    queue = [ROOT / primary]
    dirs = search_path(config_name)
    while queue:
        path = queue.pop()
        for entry in _defaults(path):
            if not isinstance(entry, dict):
                continue  # _self_, or an option of the group this file belongs to
            for key in entry:
                group = key.removeprefix("override ").removeprefix("optional ")
                group = group.strip("/").split("@")[0]
                # A group with no folder is Hydra's error (or Hydra's own), not a missing dep.
                for folder in (d / group for d in dirs if (d / group).is_dir()):
                    rel = folder.relative_to(ROOT).as_posix()
                    if rel not in {p for p, _ in found}:
                        found.append((rel, f"group in {path.relative_to(ROOT).as_posix()}"))
                        queue.extend(sorted(folder.rglob("*.yaml")))
    return found


@dataclass(frozen=True)
class Need:
    path: str
    chain: str


def closure(entry: str) -> list[Need]:
    """Module files and conf/ paths that `entry` runs or reads, each with its chain."""
    chains: dict[str, str] = {entry: entry}
    queue = [entry]
    needs: list[Need] = []
    seen_conf: set[str] = set()

    def reach(module: str, chain: str) -> None:
        # Importing a.b.c runs a/__init__.py and a/b/__init__.py first.
        parts = module.split(".")
        for end in range(1, len(parts) + 1):
            name = ".".join(parts[:end])
            if name not in chains and name not in EXEMPT_MODULES and module_file(name):
                chains[name] = chain if end == len(parts) else f"{chain}, in package {name}"
                queue.append(name)

    def need_conf(path: str, chain: str) -> None:
        if path not in seen_conf and (ROOT / path).exists():
            seen_conf.add(path)
            needs.append(Need(path, chain))

    while queue:
        module = queue.pop(0)
        chain = chains[module]
        needs.append(Need(module_file(module).relative_to(ROOT).as_posix(), chain))
        imports, conf, apps = scan(module)
        for imported, line in imports:
            if (module, imported) not in EXEMPT_IMPORTS:
                reach(imported, f"{chain}:{line} -> {imported}")
        for path, line in conf:
            need_conf(path, f"{chain}:{line} reads {path}")
        for app, line in apps:
            for path, why in hydra_configs(app):
                here = f"{chain}:{line} Hydra app {app!r}: {why}"
                need_conf(path, here)
                files = [ROOT / path] if path.endswith(".yaml") else (ROOT / path).rglob("*.yaml")
                for file in sorted(files):
                    for target in TARGET.findall(file.read_text(encoding="utf-8")):
                        if (name := _target_module(target)) is not None:
                            rel = file.relative_to(ROOT).as_posix()
                            reach(name, f"{here} -> {rel} _target_ {target} -> {name}")
    return needs


def stages(dvc_file: Path) -> Iterator[tuple[str, dict[str, Any]]]:
    """(name, body) of each stage; a foreach stage's body is its `do`."""
    for name, stage in (yaml.safe_load(dvc_file.read_text(encoding="utf-8"))["stages"]).items():
        yield name, stage.get("do", stage)


def stage_verbs(body: dict[str, Any]) -> list[str]:
    cmds = body["cmd"] if isinstance(body["cmd"], list) else [body["cmd"]]
    return [verb for cmd in cmds for verb in VERB.findall(cmd)]


def missing_deps(dvc_file: Path, dvc_dir: Path | None = None) -> list[Missing]:
    """What each stage of `dvc_file` runs or reads but does not list as a dep. Deps are
    relative to `dvc_dir` (default: the file's folder) and the stage's wdir."""
    missing = []
    for name, body in stages(dvc_file):
        base = (dvc_dir or dvc_file.parent) / body.get("wdir", ".")
        deps = {Path(os.path.relpath(base / dep, ROOT)) for dep in body.get("deps", [])}
        for verb in stage_verbs(body):
            for need in closure(cli.VERBS[verb]):
                path = Path(need.path)
                if not any(dep == path or dep in path.parents for dep in deps):
                    missing.append(Missing(name, need.path, need.chain))
    return missing


def _ids(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


@pytest.mark.parametrize("dvc_file", DVC_FILES, ids=_ids)
def test_stage_verbs_are_cli_verbs(dvc_file: Path) -> None:
    # A verb cli does not know has no entry module to check (and would not run).
    for name, body in stages(dvc_file):
        verbs = stage_verbs(body)
        assert verbs, f"stage {name}: no `uwpose VERB` in its cmd"
        for verb in verbs:
            assert verb in cli.VERBS, f"stage {name}: {verb!r} is not a verb of uwpose.cli"
            assert module_file(cli.VERBS[verb]), f"stage {name}: no module {cli.VERBS[verb]}"


@pytest.mark.parametrize("dvc_file", DVC_FILES, ids=_ids)
def test_dvc_deps_cover_imports_and_configs(dvc_file: Path) -> None:
    missing = missing_deps(dvc_file)
    assert not missing, "\n".join(map(str, missing))


def test_checker_reports_a_removed_dep(tmp_path: Path) -> None:
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text(encoding="utf-8"))
    # A new list: train_seed shares train's list through a YAML anchor and keeps it whole.
    train = dvc["stages"]["train"]
    train["deps"] = [d for d in train["deps"] if d != "src/uwpose/geometry.py"]
    copy = tmp_path / "dvc.yaml"
    copy.write_text(yaml.safe_dump(dvc, sort_keys=False), encoding="utf-8")
    missing = missing_deps(copy, dvc_dir=ROOT)
    assert [(m.stage, m.path) for m in missing] == [("train", "src/uwpose/geometry.py")]
    assert missing[0].chain.startswith("uwpose.train:")
    assert missing[0].chain.endswith("-> uwpose.geometry")


def _study_copy(tmp_path: Path, edit) -> Path:
    """The study's dvc.yaml, edited by ``edit(stages)``, in tmp_path."""
    dvc = yaml.safe_load(STUDY.read_text(encoding="utf-8"))
    edit(dvc["stages"])
    copy = tmp_path / "dvc.yaml"
    copy.write_text(yaml.safe_dump(dvc, sort_keys=False), encoding="utf-8")
    return copy


def test_checker_reports_a_dep_removed_from_the_study(tmp_path: Path) -> None:
    copy = _study_copy(tmp_path, lambda s: s["train"]["deps"].remove("conf/shared"))
    missing = missing_deps(copy, dvc_dir=STUDY.parent)  # resolved as if in studies/turbidity
    # The groups train.yaml's defaults take from its search path's conf/shared.
    assert [(m.stage, m.path) for m in missing] == [
        ("train", "conf/shared/paths"),
        ("train", "conf/shared/hydra/help"),
    ]
    assert "Hydra app 'train'" in missing[0].chain


def test_checker_resolves_study_deps_from_the_stage_wdir(tmp_path: Path) -> None:
    # Without wdir ../.. the same deps would name studies/turbidity/src/...: none counts.
    def drop_wdir(stages: dict) -> None:
        for body in stages.values():
            del body["wdir"]

    copy = _study_copy(tmp_path, drop_wdir)
    missing = {(m.stage, m.path) for m in missing_deps(copy, dvc_dir=STUDY.parent)}
    assert ("generate", "src/uwpose/generate.py") in missing
    assert ("train", "conf/train/augmentation") in missing
    assert not missing_deps(STUDY)


def test_checker_follows_lazy_relative_and_submodule_imports() -> None:
    needs = {need.path: need.chain for need in closure("uwpose.train")}
    # `from uwpose.models import PoseRegressor` inside a function: the package and its imports.
    assert "src/uwpose/models/__init__.py" in needs
    assert "src/uwpose/models/regressor.py" in needs
    # `from uwpose import tracking`: the submodule, and the package that runs first.
    assert "src/uwpose/tracking.py" in needs
    assert "src/uwpose/__init__.py" in needs
    # The error policy's modules: the Hydra entry's wrapper and the error classes.
    assert "src/uwpose/entry.py" in needs and "src/uwpose/errors.py" in needs
    # Exempt: cli (no stage imports it) and inference (only for uwpose.load).
    assert "src/uwpose/cli.py" not in needs
    assert "src/uwpose/inference.py" not in needs
    assert "conf/train/train.yaml" in needs and "conf/train/model" in needs
    assert "conf/shared/paths" in needs  # through train.yaml's hydra.searchpath


def test_no_stage_module_imports_the_cli() -> None:
    # The CLI sits above the stages: they share uwpose.entry and uwpose.errors instead.
    for verb_module in sorted(set(cli.VERBS.values())):
        for need in closure(verb_module):
            path = Path(need.path)
            if path.suffix != ".py":
                continue
            parts = path.relative_to("src").with_suffix("").parts
            module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            imported = {name for name, _ in scan(module)[0]}
            assert "uwpose.cli" not in imported, f"{module} ({need.chain}) imports uwpose.cli"
