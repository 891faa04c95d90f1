"""The package's layering: a module imports only from its own layer or lower ones (``pipeline/__init__.py``), no
stage module imports click, and only the command line imports ``stages``."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("pipeline.errors", "pipeline.core", "pipeline.io", "pipeline.config", "pipeline.data", "pipeline.synth",
          "pipeline.learn", "pipeline.calibrate", "pipeline.workflow", "stages", "pipeline.cli")


def layer_of(module: str) -> int | None:
    """The rank of the layer a dotted module name belongs to (``None`` for the package roots and other packages)."""
    if module == "pipeline.__main__":
        return LAYERS.index("pipeline.cli")
    for rank in range(len(LAYERS) - 1, -1, -1):
        if module == LAYERS[rank] or module.startswith(LAYERS[rank] + "."):
            return rank
    return None


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(source: str) -> list[tuple[int, str]]:
    """``(line, module)`` of every absolute import in ``source``, at any depth; ``from A import b`` also gives
    ``A.b`` (``from pipeline.data import store`` imports the submodule)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{alias.name}") for alias in node.names]
    return found


def violations(modules: list[tuple[str, str]]) -> list[str]:
    """Every upward import, and every click import of a stage, among ``(module name, source)`` pairs."""
    out = []
    for name, source in modules:
        own = layer_of(name)
        for line, target in imported_modules(source):
            rank = layer_of(target)
            if own is not None and rank is not None and rank > own:
                out.append(f"{name}:{line} imports {target} (layer {LAYERS[rank]}, above {LAYERS[own]})")
            if name.split(".")[0] == "stages" and target.split(".")[0] == "click":
                out.append(f"{name}:{line} imports click (stages declare; commands live in pipeline.cli)")
    return out


def project_modules() -> list[tuple[str, str]]:
    paths = sorted([*ROOT.joinpath("pipeline").rglob("*.py"), *ROOT.joinpath("stages").rglob("*.py")])
    return [(module_name(path), path.read_text()) for path in paths]


def test_layer_of_names_each_layer_and_the_roots():
    assert layer_of("pipeline.errors") == 0
    assert layer_of("pipeline.core.geometry") == 1
    assert layer_of("pipeline.learn.model.lccnet") == LAYERS.index("pipeline.learn")
    assert layer_of("stages.train") == LAYERS.index("stages")
    assert layer_of("pipeline.__main__") == LAYERS.index("pipeline.cli")
    assert layer_of("pipeline") is None and layer_of("numpy") is None
    assert layer_of("pipeline.configs") is None  # a prefix of a name is not the layer


def test_the_checker_catches_an_upward_import_and_click_in_a_stage():
    found = violations([("pipeline.core.geometry", "import numpy\nfrom pipeline.learn import training\n"),
                        ("pipeline.learn.training", "from pipeline.core import geometry\n"),
                        ("stages.train", "def f():\n    import click\n")])
    assert found == ["pipeline.core.geometry:2 imports pipeline.learn (layer pipeline.learn, above pipeline.core)",
                     "pipeline.core.geometry:2 imports pipeline.learn.training (layer pipeline.learn, above "
                     "pipeline.core)",
                     "stages.train:2 imports click (stages declare; commands live in pipeline.cli)"]


def test_no_module_imports_a_higher_layer_and_no_stage_imports_click():
    assert violations(project_modules()) == []


@pytest.mark.parametrize("argv", [["--help"], ["train", "--help"], ["calibrate", "--help"], ["import", "--help"],
                                  ["import", "kitti-raw", "--help"], ["import", "frames", "--help"],
                                  ["import", "rosbag", "--help"]])
def test_help_loads_no_torch(argv):
    code = (f"import sys\nfrom pipeline.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
            "print('torch' in sys.modules, 'zarr' in sys.modules, 'cv2' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert result.stdout.strip().splitlines()[-1] == "False False False"


def import_cycles(modules: list[tuple[str, str]]) -> list[list[str]]:
    """The import cycles among ``(module name, source)`` pairs, imports at any depth (a lazy import inside a function
    hides a cycle from Python, not from this): each a sorted list of the modules that import each other. Package
    ``__init__`` modules are left out (they gather their submodules' names by design)."""
    names = {name for name, _ in modules}
    packages = {name for name, source in modules if any(
        other.startswith(name + ".") for other in names)}
    graph = {name: {target for _, target in imported_modules(source) if target in names and target not in packages}
             for name, source in modules if name not in packages}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph.get(node, ()):
                cycles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return cycles


def test_the_cycle_finder_sees_a_lazy_import():
    found = import_cycles([("pipeline.calibrate.batch", "from pipeline.calibrate.executors import run\n"),
                           ("pipeline.calibrate.executors", "def f():\n    from pipeline.calibrate.batch import g\n"),
                           ("pipeline.calibrate.drive", "import numpy\n")])
    assert found == [["pipeline.calibrate.batch", "pipeline.calibrate.executors"]]


def test_no_modules_import_each_other():
    assert import_cycles(project_modules()) == []


def test_the_development_guide_names_every_module_in_its_layers_row():
    """docs/development.md's layer table names each module of ``pipeline/`` in the row of its package (a package below
    a layer, such as ``data/importers``, in its layer's row)."""
    rows = {line.split("|")[1].strip().strip("`").rstrip("/"): line
            for line in (ROOT / "docs" / "development.md").read_text().splitlines() if line.startswith("| `pipeline/")}
    missing = []
    for path in sorted(ROOT.joinpath("pipeline").rglob("*.py")):
        relative = path.relative_to(ROOT)
        if path.name in ("__init__.py", "__main__.py") or len(relative.parts) < 3:
            continue
        row = rows.get("/".join(relative.parts[:2]), "")
        if f"`{path.stem}`" not in row:
            missing.append(str(relative))
    assert missing == []
