"""Layers point down: every import of every module (lazy ones included) goes to its own package or
a lower layer of ``rltorch.LAYERS``; importing anything outside the training app loads no Hydra."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import rltorch

PACKAGE = Path(rltorch.__file__).parent


def _part(module: str) -> str:
    """rltorch.envs.fetch -> envs; rltorch.errors -> errors."""
    return module.split(".")[1]


def _modules() -> list[tuple[str, Path]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found.append((name, path))
    return found


def test_every_part_of_the_package_has_a_layer():
    layered = {part for layer in rltorch.LAYERS for part in layer}
    parts = {_part(name) for name, _ in _modules() if name != "rltorch"}
    assert parts == layered, f"unlayered: {sorted(parts - layered)}, gone: {sorted(layered - parts)}"


def test_no_module_imports_from_a_package_above_it():
    layer = {part: index for index, parts in enumerate(rltorch.LAYERS) for part in parts}
    upward = []
    for name, path in _modules():
        if name == "rltorch":
            continue
        source = _part(name)
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module == "rltorch":
                    targets = [f"rltorch.{alias.name}" for alias in node.names]
                elif node.module.startswith("rltorch."):
                    targets = [node.module]
            elif isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names if alias.name.startswith("rltorch.")]
            for target in targets:
                part = _part(target)
                if part != source and layer[part] >= layer[source]:
                    upward.append(
                        f"{name} (layer {layer[source] + 1}) imports {target} (layer {layer[part] + 1})"
                    )
    assert not upward, "imports that do not point down:\n" + "\n".join(upward)


@pytest.mark.slow
@pytest.mark.subprocess
def test_nothing_below_the_training_app_loads_hydra_or_omegaconf():
    below = [
        name
        for name, _ in _modules()
        if name != "rltorch" and _part(name) not in ("training", "report", "cli")
    ]
    script = (
        "import importlib, sys\n"
        f"for name in {below!r}:\n"
        "    importlib.import_module(name)\n"
        "    loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('hydra', 'omegaconf'))\n"
        "    if loaded:\n"
        "        sys.exit(f'importing {name} loaded {loaded[:3]}')\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
