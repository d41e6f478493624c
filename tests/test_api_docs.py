"""The API reference (docs/api/build.py, pdoc) builds from the docstrings without a warning,
with a page for every public module; and the release files (LICENSE, CHANGELOG, py.typed)
say what the code says."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

import bankc
from bankc import format as fmt

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("pdoc", reason="pdoc is in the [test] extra")


def _build_module():
    spec = importlib.util.spec_from_file_location("bankc_docs_build", ROOT / "docs" / "api" / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _public_modules_on_disk() -> list[str]:
    names = []
    for path in sorted((ROOT / "bankc").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if not any(p.startswith("_") for p in parts):
            names.append(".".join(parts))
    return sorted(names)


def test_the_api_reference_builds_without_warnings(tmp_path):
    """Any warning is an error here (pyproject's filterwarnings): a docstring or annotation
    pdoc cannot render fails the suite."""
    build = _build_module()
    assert sorted(build.public_modules()) == _public_modules_on_disk()
    index = build.build(tmp_path)
    assert index == tmp_path / "index.html" and index.is_file()
    for name in _public_modules_on_disk():
        assert (tmp_path / (name.replace(".", "/") + ".html")).is_file(), name
    page = (tmp_path / "bankc" / "runtime" / "read.html").read_text()
    # numpydoc sections become headings; cross references become links
    assert '<h6 id="parameters">Parameters</h6>' in page and '<h6 id="raises">Raises</h6>' in page
    assert 'href="../format.html"' in page
    assert f"bankc {bankc.__version__}" in page  # the footer names the version


def test_changelog_has_an_entry_for_the_package_and_every_format_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    package, formats = text.split("\n## Bank format\n")
    assert f"\n### {bankc.__version__} (" in package
    major, minor = map(int, fmt.FORMAT_VERSION.split("."))
    for m in range(minor + 1):
        assert re.search(rf"^### {major}\.{m} \(", formats, re.M), f"format {major}.{m}"


def test_license_and_typing_marker_ship():
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["license"] == "MIT" and "MIT License" in (ROOT / "LICENSE").read_text()
    assert "Copyright (c) 2026 bankc developers" in (ROOT / "LICENSE").read_text()
    assert project["project"]["license-files"] == ["LICENSE"]
    assert (ROOT / "bankc" / "py.typed").is_file()
    assert "py.typed" in project["tool"]["setuptools"]["package-data"]["bankc"]
    assert project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "bankc._version.__version__"}
