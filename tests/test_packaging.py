"""The installed package holds everything a run needs.

The repository keeps its folders (host/, kernels/, tuning/); pyproject.toml maps them onto the one
import package ``lsdflow`` with an explicit package list and package-data globs. These tests catch
the ways that arrangement silently breaks: a new sub-package left out of the list (its modules
are missing from a wheel), a kernel or tuning file that no glob matches (missing at run time from
an installed package only), a lookup that goes through the checkout instead of the package.
`.ci/run` also builds a wheel, installs it outside the checkout and runs a short demo.
"""
from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import lsdflow
from lsdflow.resources import kernel_dir, tuning_dir

REPO_ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


def _package_folder(name: str) -> Path:
    """The repository folder that holds package ``name`` under the package-dir mapping."""
    mapping = SETUPTOOLS["package-dir"]
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        prefix = ".".join(parts[:k])
        if prefix in mapping:
            return REPO_ROOT / mapping[prefix] / Path(*parts[k:])
    return REPO_ROOT / Path(*parts)


def test_every_python_package_under_host_is_listed():
    listed = set(SETUPTOOLS["packages"])
    host = REPO_ROOT / "host"
    found = {"lsdflow"}
    for init in host.rglob("__init__.py"):
        rel = init.parent.relative_to(host)
        if rel.parts:
            found.add("lsdflow." + ".".join(rel.parts))
    assert found - listed == set(), "add these packages to [tool.setuptools] packages"
    for name in listed:
        folder = _package_folder(name)
        data_only = name.startswith("lsdflow.kernels.")
        assert folder.is_dir() and (data_only or (folder / "__init__.py").is_file()), \
            f"{name}: {folder} is not a package folder"


def test_every_kernel_folder_is_listed_as_a_data_package():
    listed = set(SETUPTOOLS["packages"])
    for folder in (REPO_ROOT / "kernels").rglob("*"):
        if folder.is_dir() and folder.name != "__pycache__":
            rel = folder.relative_to(REPO_ROOT / "kernels")
            name = "lsdflow.kernels." + ".".join(rel.parts)
            assert name in listed, f"kernels/{rel.as_posix()}: add {name} to [tool.setuptools] packages"


def test_every_folder_with_python_modules_is_a_package():
    for py in (REPO_ROOT / "host").rglob("*.py"):
        if "__pycache__" in py.parts:
            continue
        assert (py.parent / "__init__.py").is_file(), \
            f"{py.parent} holds {py.name} but no __init__.py: it would be left out of the wheel"


def _package_data_matches(root: Path) -> set[Path]:
    """Files under ``root`` that the package-data globs ship: each listed package's folder,
    its own files only (setuptools expands the globs like glob.glob, per package)."""
    globs = SETUPTOOLS["package-data"]["*"]
    folders = {_package_folder(n) for n in SETUPTOOLS["packages"]}
    return {p for f in folders if f.is_relative_to(root) for g in globs for p in f.glob(g) if p.is_file()}


def _data_files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc")
            and "__pycache__" not in p.parts}


def test_package_data_globs_cover_every_kernel_source():
    root = REPO_ROOT / "kernels"
    missing = _data_files(root) - _package_data_matches(root)
    assert not missing, f"not shipped in the wheel (extend package-data): {sorted(missing)}"
    assert any(p.suffix == ".cl" for p in _data_files(root))


def test_package_data_globs_cover_every_tuning_file():
    root = REPO_ROOT / "tuning"
    shipped = _package_data_matches(root)
    missing = {p for p in _data_files(root) if p.suffix == ".json"} - shipped
    assert not missing, f"not shipped in the wheel (extend package-data): {sorted(missing)}"


def test_resources_resolve_through_the_package():
    # in this (editable) install the package data is the checkout's folders, found by import
    assert kernel_dir() == (REPO_ROOT / "kernels").resolve()
    assert tuning_dir() == (REPO_ROOT / "tuning").resolve()
    assert (kernel_dir() / "tracking" / "fused.cl").is_file()
    assert Path(lsdflow.__file__).resolve().parent == (REPO_ROOT / "host").resolve()


def test_console_script_points_at_the_package():
    assert PYPROJECT["project"]["scripts"]["lsdflow"] == "lsdflow.cli:main"


def test_the_package_imports_outside_the_checkout(tmp_path):
    code = ("import lsdflow.cli, lsdflow.resources as r; "
            "print(r.kernel_dir()); print(r.tuning_dir())")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    kdir, tdir = proc.stdout.split()
    assert (Path(kdir) / "mapping" / "fused.cl").is_file()
    assert any(Path(tdir).glob("*.json"))
