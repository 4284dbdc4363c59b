"""pyproject.toml declares what the code imports: every third-party module that platform/ and agents/
import (at the top or inside a function) is a declared dependency, every one that only tests/ import
is in the ``test`` extra, and nothing is declared that nothing imports, except the few listed below,
which the project needs without importing them."""
from __future__ import annotations

import ast
import importlib.metadata
import re
import sys
import tomllib
from functools import cache

from tests.helpers import ROOT

OWN = {"platform", "agents", "tests", "conftest"}
PROJECT_DIRS, TEST_DIRS = ("platform", "agents"), ("tests",)
# Declared, needed, never imported: distribution -> who needs it.
NEEDED_WITHOUT_IMPORT = {
    "pyarrow": "pandas' parquet engine (read_parquet / to_parquet of the ComplexPeg-Hole table)",
    "imageio-ffmpeg": "imageio's ffmpeg, which writes the evaluation videos (platform/report/video.py)",
    "psutil": "MLflow's system metrics (tracking.system_metrics_every_s)",
    "submitit": "the parallel and slurm launchers' jobs run through it (hydra-submitit-launcher)",
}
TEST_NEEDED_WITHOUT_IMPORT = {
    "pytest-xdist": "`make test` runs pytest -n (two workers)",
}
# Imported, but no distribution's: the official TD-MPC2 checkout's modules, which the harness puts on
# sys.path itself (platform/bench/official_tdmpc2_harness.py).
NOT_DISTRIBUTIONS = {("platform/bench/official_tdmpc2_harness.py", "common"),
                     ("platform/bench/official_tdmpc2_harness.py", "tdmpc2")}
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;]+)$")


def normalized(name: str) -> str:
    """PEP 503."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _declared() -> tuple[dict[str, str], dict[str, str]]:
    """{normalized name: requirement} of [project] dependencies and of the test extra."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def names(requirements):
        out = {}
        for requirement in requirements:
            name = re.split(r"[\s\[<>=!~;]", requirement, maxsplit=1)[0]
            out[normalized(name)] = requirement
        return out

    return names(project["dependencies"]), names(project.get("optional-dependencies", {}).get("test", []))


def _imports(path) -> set[str]:
    """Top-level names of the absolute imports in one file, function-local ones too."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


@cache
def _third_party(dirs: tuple[str, ...]) -> dict[str, str]:
    """{module: the first file importing it} for the third-party imports under ``dirs``."""
    out = {}
    files = [path for top in dirs for path in sorted((ROOT / top).rglob("*.py"))]
    if "tests" in dirs:
        files.append(ROOT / "conftest.py")
    for path in files:
        relative = path.relative_to(ROOT).as_posix()
        for name in sorted(_imports(path)):
            if name in sys.stdlib_module_names or name in OWN or (relative, name) in NOT_DISTRIBUTIONS:
                continue
            if (path.parent / f"{name}.py").exists() or (path.parent / name / "__init__.py").exists():
                continue  # a script's import of the module beside it (python path/to/script.py)
            out.setdefault(name, relative)
    return out


@cache
def _providers() -> dict[str, list[str]]:
    return importlib.metadata.packages_distributions()


def _distributions(module: str, where: str) -> list[str]:
    found = _providers().get(module)
    assert found, (f"{where} imports {module!r}, which no installed distribution provides: install and declare "
                   f"it in pyproject.toml, or list it in tests/test_packaging.py NOT_DISTRIBUTIONS with the reason")
    return sorted(set(found), key=lambda d: (normalized(d) != normalized(module), normalized(d)))


def _pin(distribution: str) -> str:
    return f"{normalized(distribution)}=={importlib.metadata.version(distribution).split('+')[0]}"


def _check_declared(dirs, declared: dict[str, str], table: str) -> set[str]:
    """Each third-party import under ``dirs`` in ``declared``; returns the distributions imported."""
    used = set()
    for module, where in _third_party(dirs).items():
        distributions = _distributions(module, where)
        names = {normalized(d) for d in distributions}
        assert names & set(declared), (f"add '{_pin(distributions[0])}' to pyproject.toml {table} "
                                       f"({where} imports {module})")
        used |= names
    return used


def test_every_project_import_is_a_declared_dependency():
    dependencies, _ = _declared()
    _check_declared(PROJECT_DIRS, dependencies, "dependencies")


def test_every_tests_only_import_is_in_the_test_extra():
    dependencies, test = _declared()
    project = {normalized(d) for m, w in _third_party(PROJECT_DIRS).items() for d in _distributions(m, w)}
    for module, where in _third_party(TEST_DIRS).items():
        distributions = _distributions(module, where)
        names = {normalized(d) for d in distributions}
        if names & project:
            continue  # the project imports it too: a dependency (checked above)
        assert names & set(test), (f"add '{_pin(distributions[0])}' to pyproject.toml "
                                   f"[project.optional-dependencies] test ({where} imports {module}, the project does not)")
        assert not names & set(dependencies), (f"move '{dependencies[next(iter(names & set(dependencies)))]}' "
                                               f"from pyproject.toml dependencies to the test extra (only {where} "
                                               f"and other tests import {module})")


def test_no_declared_dependency_is_unused():
    dependencies, test = _declared()
    project = _check_declared(PROJECT_DIRS, dependencies, "dependencies")
    tests = {normalized(d) for m, w in _third_party(TEST_DIRS).items() for d in _distributions(m, w)}
    for name, requirement in dependencies.items():
        assert name in project or name in NEEDED_WITHOUT_IMPORT, (
            f"remove '{requirement}' from pyproject.toml dependencies (platform/ and agents/ never import it), "
            f"or list it in tests/test_packaging.py NEEDED_WITHOUT_IMPORT with who needs it")
    for name, requirement in test.items():
        assert name in tests - project or name in TEST_NEEDED_WITHOUT_IMPORT, (
            f"remove '{requirement}' from pyproject.toml's test extra (tests/ never import it, or the project "
            f"does and it belongs in dependencies), or list it in TEST_NEEDED_WITHOUT_IMPORT with why")
    for name in NEEDED_WITHOUT_IMPORT:
        assert name in dependencies, f"add '{_pin(name)}' to pyproject.toml dependencies ({NEEDED_WITHOUT_IMPORT[name]})"
    for name in TEST_NEEDED_WITHOUT_IMPORT:
        assert name in test, f"add '{_pin(name)}' to pyproject.toml's test extra ({TEST_NEEDED_WITHOUT_IMPORT[name]})"


def test_every_dependency_is_pinned_to_the_installed_version():
    dependencies, test = _declared()
    for name, requirement in {**dependencies, **test}.items():
        match = PIN.match(requirement.replace(" ", ""))
        assert match, f"pin '{requirement}' in pyproject.toml to one version: '{_pin(name)}'"
        installed = importlib.metadata.version(name).split("+")[0]  # torch's local label (+cpu) aside
        assert installed == match[3], (f"pyproject.toml pins '{requirement}' but {installed} is installed: "
                                       f"run `make setup` (or change the pin to '{_pin(name)}')")


def test_make_installs_the_test_extra():
    install = [line for line in (ROOT / "Makefile").read_text().splitlines() if "pip install" in line]
    assert install and all("'.[test]'" in line for line in install), \
        "install the test extra in the Makefile: pip install ... -e '.[test]'"


def _lowest_python(specifier: str) -> tuple[int, ...]:
    """The lowest Python a Requires-Python admits, from its >= clauses (0 where it has none)."""
    bounds = [tuple(int(part) for part in clause.strip()[2:].strip().split(".")[:2])
              for clause in specifier.split(",") if clause.strip().startswith(">=")]
    return max(bounds, default=(0,))


def test_requires_python_admits_no_python_a_pinned_dependency_refuses():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lowest = _lowest_python(project["requires-python"])
    dependencies, test = _declared()
    for name in {**dependencies, **test}:
        needs = _lowest_python(importlib.metadata.metadata(name).get("Requires-Python") or "")
        assert needs <= lowest, (f"raise requires-python in pyproject.toml to >={'.'.join(map(str, needs))} "
                                 f"({name} {importlib.metadata.version(name)} needs it)")
