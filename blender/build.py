"""Builds the Blender extension: ``dist/cvp_rs_blender-<version>.zip``.

The zip holds the add-on (``blender/cvp_rs_blender``), its ``blender_manifest.toml`` with the
wheels listed, and ``wheels/``: the abi3 ``cvp_rs`` wheel and the pure-Python packages that
``import cvp_rs`` needs and Blender lacks (pygltflib and its dependencies; Blender bundles numpy,
and cvp_rs imports trimesh, matplotlib and tqdm only for features the add-on does not use).

The cvp_rs wheel is, in this order: ``--wheel FILE`` (from ``maturin build`` or ``pip wheel .
--no-deps``), or assembled from the importable cvp_rs package with its compiled ``_core``
(what ``pip install .`` installed, or a source tree with ``_core.abi3.so`` beside it), so that CI
need not compile twice. The dependency wheels are downloaded at build time with ``pip download
--only-binary=:all:`` for Blender's Python (3.11, manylinux x86-64), or taken from ``--deps DIR``.

    python blender/build.py [-o dist] [--wheel cvp_rs-….whl] [--deps DIR]
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import importlib.util
import io
import os
import re
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
ADDON = HERE / "cvp_rs_blender"
#: What ``import cvp_rs`` needs beyond numpy (Blender's own).
DEPENDENCIES = ["pygltflib>=1.16"]
BLENDER_PYTHON = "3.11"
PLATFORM = "manylinux2014_x86_64"


def project_version() -> str:
    m = re.search(r'^version\s*=\s*"([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)
    if not m:
        raise SystemExit("pyproject.toml: no version")
    return m.group(1)


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def assemble_wheel(package_dir: Path, version: str, out_dir: Path) -> Path:
    """A wheel of the cvp_rs package directory (with its compiled ``_core``)."""
    cores = sorted(package_dir.glob("_core*.so")) + sorted(package_dir.glob("_core*.pyd"))
    if not cores:
        raise SystemExit(f"{package_dir}: no compiled _core: install cvp_rs (pip install .) or pass --wheel")
    if not any(".abi3." in c.name for c in cores):
        raise SystemExit(f"{cores[0]}: not an abi3 build (Blender's Python may differ): pass --wheel")
    plat = sysconfig.get_platform().replace("-", "_").replace(".", "_")
    name = f"cvp_rs-{version}-cp39-abi3-{plat}.whl"
    info = f"cvp_rs-{version}.dist-info"
    files: list[tuple[str, bytes]] = []
    for p in sorted(package_dir.rglob("*")):
        if p.is_dir() or "__pycache__" in p.parts or p.suffix == ".pyc":
            continue
        if p.name.startswith("_core") and p not in cores:
            continue
        files.append((f"cvp_rs/{p.relative_to(package_dir).as_posix()}", p.read_bytes()))
    meta = (
        f"Metadata-Version: 2.1\nName: cvp-rs\nVersion: {version}\nRequires-Python: >=3.9\n"
        "Requires-Dist: numpy>=1.22\nRequires-Dist: pygltflib>=1.16\n"
    )
    wheel = (
        "Wheel-Version: 1.0\nGenerator: cvp-rs blender/build.py\nRoot-Is-Purelib: false\n"
        f"Tag: cp39-abi3-{plat}\n"
    )
    files += [(f"{info}/METADATA", meta.encode()), (f"{info}/WHEEL", wheel.encode())]
    record = "\n".join([_record_line(n, d) for n, d in files] + [f"{info}/RECORD,,"]) + "\n"
    files.append((f"{info}/RECORD", record.encode()))
    out = out_dir / name
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for n, d in files:
            z.writestr(n, d)
    return out


def installed_package() -> Path:
    spec = importlib.util.find_spec("cvp_rs")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("cvp_rs is not importable: install it (pip install .) or pass --wheel")
    return Path(list(spec.submodule_search_locations)[0])


def download_dependencies(out_dir: Path) -> list[Path]:
    cmd = [
        sys.executable, "-m", "pip", "download", "-q", "--disable-pip-version-check",
        "--only-binary=:all:", "--python-version", BLENDER_PYTHON, "--platform", PLATFORM,
        "-d", str(out_dir), *DEPENDENCIES,
    ]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"pip download {' '.join(DEPENDENCIES)} failed:\n{r.stderr[-2000:]}")
    return sorted(out_dir.glob("*.whl"))


def manifest_with_wheels(text: str, wheels: list[str], version: str) -> str:
    listed = "wheels = [\n" + "".join(f'  "./wheels/{w}",\n' for w in wheels) + "]"
    text = re.sub(r"^wheels = \[[^\]]*\]", listed, text, flags=re.M)
    return re.sub(r'^version = "[^"]*"', f'version = "{version}"', text, count=1, flags=re.M)


def build(out_dir: Path, wheel: Path | None = None, deps: Path | None = None) -> Path:
    version = project_version()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        core = wheel if wheel is not None else assemble_wheel(installed_package(), version, t)
        if deps is not None:
            dep_wheels = sorted(deps.glob("*.whl"))
        else:
            (t / "deps").mkdir()
            dep_wheels = download_dependencies(t / "deps")
        dep_wheels = [w for w in dep_wheels if not w.name.lower().startswith(("numpy-", "cvp_rs-"))]
        wheels = [core, *dep_wheels]
        manifest = manifest_with_wheels(
            (ADDON / "blender_manifest.toml").read_text(), [w.name for w in wheels], version
        )
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for p in sorted(ADDON.rglob("*")):
                if p.is_dir() or "__pycache__" in p.parts or p.name == "blender_manifest.toml":
                    continue
                z.write(p, p.relative_to(ADDON).as_posix())
            z.writestr("blender_manifest.toml", manifest)
            for w in wheels:
                z.write(w, f"wheels/{w.name}")
        out = out_dir / f"cvp_rs_blender-{version}.zip"
        part = out.with_name(f".{out.name}.tmp")
        part.write_bytes(buf.getvalue())
        os.replace(part, out)  # atomic: an interrupted build leaves no half zip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "dist")
    ap.add_argument(
        "--wheel", type=Path, help="a built cvp_rs wheel (else assembled from the installed package)"
    )
    ap.add_argument("--deps", type=Path, help="a folder of dependency wheels (else pip download)")
    a = ap.parse_args(argv)
    out = build(a.out, a.wheel, a.deps)
    with zipfile.ZipFile(out) as z:
        names = [n for n in z.namelist() if n.startswith("wheels/")]
    print(f"{out} ({out.stat().st_size / 1e6:.1f} MB): {', '.join(Path(n).name for n in names)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
