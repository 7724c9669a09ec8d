"""A non-editable install must carry every package, the config tree and the model assets."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"ramiel_lab": "ramiel_lab", "conf": "ramiel_lab_conf", "plugins": "ramiel_lab_plugins",
           "trials": "ramiel_lab_trials", "analysis": "ramiel_lab_analysis"}


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> tuple[zipfile.ZipFile, str]:
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "--no-build-isolation", "-w", str(out), str(ROOT)],
                          check=True, capture_output=True, text=True)
    (whl,) = out.glob("ramiel_lab-*.whl")
    return zipfile.ZipFile(whl), proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def wheel(build) -> zipfile.ZipFile:
    return build[0]


def test_build_prints_no_setuptools_warning(build):
    """A fresh install must not print setuptools' "absent from the packages configuration"
    (or any other) warning about this project's layout."""
    log = build[1]
    bad = [ln for ln in log.splitlines() if "Warning" in ln or "absent from" in ln]
    assert not bad, "\n".join(bad)


def test_every_folder_with_files_is_a_listed_package():
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    for folder, pkg in FOLDERS.items():
        for d in [ROOT / folder, *(p for p in (ROOT / folder).rglob("*") if p.is_dir())]:
            if d.name == "__pycache__" or not any(
                    f.suffix in (".py", ".yaml", ".md", ".xml", ".dbc") for f in d.iterdir()):
                continue
            rel = d.relative_to(ROOT / folder).parts
            name = ".".join((pkg, *rel))
            assert name in listed, f"{d.relative_to(ROOT)} ships files but {name} is not in " \
                                   "pyproject.toml [tool.setuptools] packages"


def test_wheel_has_every_package_and_no_bare_names(wheel):
    names = set(wheel.namelist())
    for folder, pkg in FOLDERS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.relative_to(ROOT / folder).as_posix()
            assert f"{pkg}/{rel}" in names, f"{pkg}/{rel} missing from the wheel"
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == set(FOLDERS.values())  # nothing installs bare trials/plugins/analysis


def test_wheel_ships_config_tree_and_model_docs(wheel):
    names = set(wheel.namelist())
    for y in (ROOT / "conf").rglob("*.yaml"):
        assert f"ramiel_lab_conf/{y.relative_to(ROOT / 'conf').as_posix()}" in names
    assert "ramiel_lab_plugins/mujoco/README.md" in names
    eps = next(n for n in names if n.endswith("entry_points.txt"))
    text = wheel.read(eps).decode()
    assert "[ramiel_lab.backends]" in text and "[ramiel_lab.trials]" in text
