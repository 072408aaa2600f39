"""One version number (issue #29 item 12): ``warpvol.__version__`` read 0.2.0 where the README's
changelog says 0.3. pyproject.toml takes the version from ``warpvol.__version__`` (setuptools'
``attr:``), so the package's metadata, ``warpvol --version`` and the changelog cannot disagree."""

import ast
import re
import tomllib
from pathlib import Path

import pytest

import warpvol

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_takes_its_version_from_warpvol():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"], "a second version number in pyproject.toml"
    assert "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "warpvol.__version__"}
    # setuptools reads the attribute without importing warpvol: it must be a plain string literal
    tree = ast.parse((ROOT / "warpvol" / "__init__.py").read_text())
    values = [n.value.value for n in ast.walk(tree) if isinstance(n, ast.Assign) and isinstance(n.value, ast.Constant)
              and any(isinstance(t, ast.Name) and t.id == "__version__" for t in n.targets)]
    assert values == [warpvol.__version__]


def test_setuptools_builds_the_version_of_warpvol():
    pyprojecttoml = pytest.importorskip("setuptools.config.pyprojecttoml")
    config = pyprojecttoml.read_configuration(ROOT / "pyproject.toml", expand=True)
    assert config["project"]["version"] == warpvol.__version__


def test_the_changelog_names_this_version():
    readme = (ROOT / "README.md").read_text()
    newest = re.search(r"^## Changelog\n+### (.+)$", readme, flags=re.M).group(1)
    assert newest.split()[0] == warpvol.__version__ == "0.3.0", newest
