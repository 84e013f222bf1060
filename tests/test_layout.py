"""The layout's one rule: services import only the kernel, never each other."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SERVICES = ("controller", "learning", "robot_bridge", "recorder")
#: the app layer, one package: the one place that composes the services (CLI, up, reproduce,
#: experiments, bench)
APP = ("motionmesh.app", "motionmesh.__main__")


def _modules(package: str):
    for path in sorted((ROOT / package).rglob("*.py")):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        yield name.removesuffix(".__init__"), path


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_no_service_imports_another_service():
    offences = []
    for service in SERVICES:
        for name, path in _modules(service):
            others = _imports(path) & (set(SERVICES) - {service})
            if others:
                offences.append(f"{name} imports {sorted(others)}")
    assert not offences, offences


def test_the_kernel_imports_no_service_package():
    offences = []
    for name, path in _modules("motionmesh"):
        if name.startswith(APP):
            continue
        services = _imports(path) & set(SERVICES)
        if services:
            offences.append(f"{name} imports {sorted(services)}")
    assert not offences, offences


def test_importing_the_kernel_loads_no_service_package():
    kernel = [name for name, _ in _modules("motionmesh") if not name.startswith(APP)]
    code = ("import sys\n" + "".join(f"import {name}\n" for name in kernel)
            + f"print(sorted(m for m in sys.modules if m.split('.')[0] in {SERVICES!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
