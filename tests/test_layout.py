"""The layout is the architecture: controllers/, decoding/ and hardware/ never touch MuJoCo."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIMULATOR_MODULES = {"mujoco", "dm_control", "dm_env", "bsi_mj"}


@pytest.mark.parametrize("package", ["controllers", "decoding", "hardware"])
def test_package_imports_no_simulator(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in SIMULATOR_MODULES, f"{path.name} imports {name}"


def test_packages_work_with_mujoco_blocked():
    """Import every module of the three packages with mujoco made unimportable."""
    code = (
        "import sys, pkgutil, importlib\n"
        "sys.modules['mujoco'] = None; sys.modules['dm_control'] = None\n"
        "for pkg in ('controllers', 'decoding', 'hardware'):\n"
        "    mod = importlib.import_module(pkg)\n"
        "    for info in pkgutil.iter_modules(mod.__path__):\n"
        "        importlib.import_module(f'{pkg}.{info.name}')\n"
        "import controllers.robot_spec, bsi_mj.maps\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
