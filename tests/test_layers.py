"""Dependencies run one way: systems/ (the paper's blocks) <- the uavdiagram library
(config, resolve, builder, metrics, simulate) <- analysis/ <- the top layer
(uavdiagram.cli, uavdiagram.run_outputs). Every import statement counts, the ones inside
functions included."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the package's modules above analysis/
TOP = {"uavdiagram.cli", "uavdiagram.run_outputs"}


def _imports(path: Path) -> set[str]:
    """Every module named by an import statement of ``path`` (absolute imports)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _modules(package: str):
    for path in sorted((ROOT / package).glob("*.py")):
        yield f"{package}.{path.stem}", _imports(path)


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


@pytest.mark.parametrize("module, imports", list(_modules("systems")), ids=lambda x: x if isinstance(x, str) else "")
def test_the_blocks_import_no_assembly(module, imports):
    assert not {n for n in imports if _within(n, "uavdiagram") or _within(n, "analysis")}, module


@pytest.mark.parametrize("module, imports", list(_modules("uavdiagram")), ids=lambda x: x if isinstance(x, str) else "")
def test_the_library_imports_no_analysis(module, imports):
    if module in TOP:
        return
    assert not {n for n in imports if _within(n, "analysis") or n in TOP}, module


@pytest.mark.parametrize("module, imports", list(_modules("analysis")), ids=lambda x: x if isinstance(x, str) else "")
def test_analysis_builds_on_the_library_not_the_top(module, imports):
    assert not imports & TOP, module
