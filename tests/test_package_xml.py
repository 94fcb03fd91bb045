"""package.xml declares every runtime dependency of spin_att_nodes: each third-party module the
package (and its launch file) imports, and each ROS message package whose types it uses."""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from spin_att_nodes.nodes.replay import CLOCK_TYPE, STRING_TYPE
from spin_att_nodes.nodes.topics import END_TYPE, LOG_TIMES_TYPE, TOPIC_TYPES

PKG = Path(__file__).resolve().parents[1] / "src" / "spin_att_nodes"
REQUIREMENTS = Path(__file__).resolve().parents[1] / "requirements.txt"
# import name -> (package.xml key, requirements.txt distribution or None for ROS packages)
KEYS = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
    "yaml": ("python3-yaml", "PyYAML"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "rosbags": ("python3-rosbags-pip", "rosbags"),
    "mcap": ("python3-mcap-pip", "mcap"),
    "zstandard": ("python3-zstandard", "zstandard"),
    "backports": ("python3-backports-zstd-pip", "backports.zstd"),  # the only backports module used
    "ppigrf": ("python3-ppigrf-pip", "ppigrf"),
    "numba": ("python3-numba", "numba"),
    "llvmlite": ("python3-llvmlite-pip", "llvmlite"),  # numba's code generator: the bank's vector lanes
    "dask": ("python3-dask-pip", "dask"),
    "distributed": ("python3-distributed-pip", "distributed"),
    "pyarrow": ("python3-pyarrow-pip", "pyarrow"),
}


def _imports(paths: list[Path]) -> set[str]:
    names: set[str] = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"spin_att_nodes", "__future__"}


def _declared() -> set[str]:
    root = ET.parse(PKG / "package.xml").getroot()
    return {e.text.strip() for e in root if e.tag in ("exec_depend", "depend") and e.text}


def test_every_import_is_declared() -> None:
    sources = sorted((PKG / "spin_att_nodes").rglob("*.py")) + sorted((PKG / "launch").glob("*.py"))
    imported = _imports(sources)
    assert {"numpy", "rclpy", "rosbags", "mcap", "launch", "launch_ros"} <= imported
    keys = {KEYS.get(name, (name, None))[0] for name in imported}
    assert keys - _declared() == set(), "declare these in package.xml (and map pip modules in KEYS)"


def test_every_message_package_used_is_declared() -> None:
    typenames = set(TOPIC_TYPES.values()) | {END_TYPE, CLOCK_TYPE, LOG_TIMES_TYPE, STRING_TYPE, "builtin_interfaces/msg/Time"}
    packages = {t.split("/")[0] for t in typenames}
    assert {"tf2_msgs", "rosgraph_msgs", "spin_att_msgs"} <= packages
    assert packages - _declared() == set()


def test_pip_keys_are_pinned_in_requirements() -> None:
    pinned = {m.group(1).lower() for m in re.finditer(r"^([A-Za-z0-9_.-]+)==", REQUIREMENTS.read_text(), re.M)}
    for _, dist in KEYS.values():
        assert dist.lower() in pinned, dist
    custom = (PKG / "rosdep.yaml").read_text()
    for key, _ in KEYS.values():
        if key.endswith("-pip") and key != "python3-rosbags-pip":  # rosdistro has python3-rosbags-pip
            assert f"\n{key}:" in f"\n{custom}", key
