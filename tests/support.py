"""What many test files share: the repository's root, and the scripts in tools/ (not a
package: tests load them by path)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
"""The repository's root."""
TOOLS = ROOT / "tools"


def tool_path(name: str) -> Path:
    """``tools/NAME.py``."""
    return TOOLS / f"{name}.py"


def load_tool(name: str) -> ModuleType:
    """Import ``tools/NAME.py`` as module ``NAME`` (registered, so its dataclasses can look
    their module up)."""
    spec = importlib.util.spec_from_file_location(name, tool_path(name))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def refusal(module: ModuleType, argv: list[str], capsys: Any) -> list[str]:
    """Run the tool's ``main(argv)`` in this process, expect exit status 2, and return
    its stderr lines (a subprocess would cost a fresh interpreter's imports per case)."""
    with pytest.raises(SystemExit) as stopped:
        module.main(argv)
    assert stopped.value.code == 2
    return capsys.readouterr().err.strip().splitlines()
