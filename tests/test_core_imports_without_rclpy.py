"""Every core module (everything but spin_att_nodes.nodes) imports with rclpy blocked."""
from __future__ import annotations

import pkgutil
import subprocess
import sys

import spin_att_nodes

SCRIPT = r"""
import importlib, pkgutil, sys
sys.modules["rclpy"] = None  # any `import rclpy` now raises ImportError
for name in ("rclpy", "rosidl_runtime_py", "spin_att_msgs"):
    sys.modules[name] = None
import spin_att_nodes
failed = []
for info in pkgutil.walk_packages(spin_att_nodes.__path__, "spin_att_nodes."):
    if info.name.startswith("spin_att_nodes.nodes") or info.name.endswith(".__main__"):
        continue
    try:
        importlib.import_module(info.name)
    except Exception as exc:
        failed.append(f"{info.name}: {type(exc).__name__}: {exc}")
print("\n".join(failed))
sys.exit(1 if failed else 0)
"""


def test_core_modules_import_without_rclpy() -> None:
    result = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_check_sees_the_modules() -> None:
    names = [i.name for i in pkgutil.walk_packages(spin_att_nodes.__path__, "spin_att_nodes.")]
    assert "spin_att_nodes.io.bag" in names and "spin_att_nodes.cli.info" in names
    assert "spin_att_nodes.nodes.base" in names  # excluded above, not missed
