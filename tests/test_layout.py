"""The runtime package holds only the runtime: no training code, no tools-only dependency, no simulator."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OFFLINE = ("teleopd_train", "tqdm", "matplotlib")  # the `tools` extra and the training package


def imported_modules(path: Path) -> set[str]:
    """Absolute names of every module `path` imports, at any depth (relative imports resolved)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(x for x in (base, node.module) if x)
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


def test_the_package_never_imports_training_code_or_tools_dependencies():
    """No module of teleopd/ imports teleopd_train, tqdm or matplotlib."""
    offenders = {str(p.relative_to(ROOT)): sorted(m for m in imported_modules(p) if m.split(".")[0] in OFFLINE)
                 for p in (ROOT / "teleopd").rglob("*.py")}
    assert {p: m for p, m in offenders.items() if m} == {}


def test_the_recognition_stages_do_not_import_the_simulator():
    """teleopd.hand, teleopd.gesture and the stages import nothing of teleopd.sim."""
    paths = [*(ROOT / "teleopd" / "hand").rglob("*.py"), *(ROOT / "teleopd" / "gesture").rglob("*.py"),
             *(ROOT / "teleopd" / "stages").rglob("*.py")]
    offenders = {str(p.relative_to(ROOT)): sorted(m for m in imported_modules(p) if m.startswith("teleopd.sim"))
                 for p in paths}
    assert {p: m for p, m in offenders.items() if m} == {}


@pytest.mark.slow
def test_a_started_daemon_has_loaded_no_training_code():
    """`teleopd run`'s modules and every stage with its shipped model load without teleopd_train or matplotlib."""
    code = (
        "import sys; from teleopd import cli, service, daemon; cli.build_parser('run');"
        "from teleopd.config import BindingConfig; from teleopd.stages import build_stages;"
        "build_stages(BindingConfig());"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('teleopd_train', 'matplotlib', 'pink')"
        " or m.startswith('teleopd.sim')))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
