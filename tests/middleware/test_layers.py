"""The layers of docs/architecture.md hold: each imports only the layers to its left.

tactile_mw (middleware) <- perception (pure numpy) <- modules (glue) <- bench. perception may use the
middleware's exception hierarchy and its atomic file writer, nothing of transport.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LAYERS = ("tactile_mw", "perception", "modules", "bench")
#: What perception may import of the middleware.
PERCEPTION_MAY_USE = {"tactile_mw.errors", "tactile_mw.files"}


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth of the file (lazy imports included)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
    return found


def breaches(layer: str) -> list[str]:
    later = set(LAYERS[LAYERS.index(layer) + 1 :])
    found = []
    for path in sorted((REPO / layer).rglob("*.py")):
        for name in imports_of(path):
            top = name.split(".")[0]
            if top in later:
                found.append(f"{path.relative_to(REPO)} imports {name}")
            elif layer == "perception" and top == "tactile_mw" and name not in PERCEPTION_MAY_USE:
                found.append(
                    f"{path.relative_to(REPO)} imports {name} (perception knows nothing of transport)"
                )
    return found


@pytest.mark.parametrize("layer", LAYERS[:-1])
def test_a_layer_imports_only_the_layers_to_its_left(layer: str) -> None:
    assert breaches(layer) == []


def test_the_check_sees_an_import_across_the_layers(tmp_path: Path) -> None:
    sample = tmp_path / "sample.py"
    sample.write_text("def f():\n    from modules.backends import Backend\n    import bench.transport\n")
    assert imports_of(sample) == {"modules.backends", "bench.transport"}
