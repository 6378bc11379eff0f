"""The package's layout: the pipeline's stages import downwards only, in Rust and in Python."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "rust" / "cvp-core" / "src"
PACKAGE = ROOT / "python" / "cvp_rs"

#: Which top-level core modules each stage may use (besides `error` and itself).
RUST_ALLOWED = {
    "mesh": set(),
    "io": {"mesh"},
    "cross": {"mesh"},
    "register": {"mesh"},
    "complete": {"mesh", "io", "register"},
    "volume": {"mesh"},
    "transfer": {"mesh", "io", "cross", "volume"},
}


def _rust_uses(stage: str) -> set[str]:
    files = [CORE / f"{stage}.rs"] if (CORE / f"{stage}.rs").exists() else list((CORE / stage).rglob("*.rs"))
    assert files, f"no sources for core stage {stage}"
    used = set()
    for f in files:
        # Code only: doc comments may link to later stages.
        code = re.sub(r"//.*", "", f.read_text())
        used |= set(re.findall(r"crate::(\w+)", code))
    return used - {"error", "CvpError", "Result", stage, "test_meshes"}


def test_core_stages_import_downwards_only():
    stages = {p.stem for p in CORE.iterdir() if p.is_dir() or p.suffix == ".rs"} - {
        "lib",
        "error",
        "test_meshes",
    }
    assert stages == set(RUST_ALLOWED), f"core stages outside the layout rule: {stages ^ set(RUST_ALLOWED)}"
    for stage, allowed in RUST_ALLOWED.items():
        extra = _rust_uses(stage) - allowed
        assert not extra, f"cvp-core `{stage}` uses {sorted(extra)} (allowed: {sorted(allowed)})"


def _runtime_imports(path: Path) -> set[str]:
    """Sibling modules imported at run time (imports under `if TYPE_CHECKING:` are left out)."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip or not isinstance(node, ast.ImportFrom) or node.level != 1:
            continue
        if node.module:
            out.add(node.module.split(".")[0])
        else:
            out |= {a.name for a in node.names}
    return out


def test_python_modules_have_no_import_cycles():
    graph = {p.stem: _runtime_imports(p) for p in PACKAGE.glob("*.py")}

    def reachable(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for d in graph.get(todo.pop(), ()):
                if d not in seen:
                    seen.add(d)
                    todo.append(d)
        return seen

    cycles = sorted(m for m in graph if m in reachable(m))
    assert not cycles, f"import cycles through {cycles}"
