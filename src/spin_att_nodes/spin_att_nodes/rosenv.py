"""The process environment that runs rclpy with the project's built ``spin_att_msgs`` (ROS-free).

On a normal ROS 2 install ``source ros2_ws/install/setup.bash`` provides this. Here ROS 2 comes
from wheels inside the venv, and the colcon workspace ``ros2_ws/`` lives next to the sources, so
the environment is computed from the repository location instead:

* ``AMENT_PREFIX_PATH`` / ``CMAKE_PREFIX_PATH``: the workspace install prefixes, then the venv;
* ``PYTHONPATH``: ``spin_att_msgs``'s ``lib/python3.X/site-packages`` (the generated message
  modules); ``spin_att_nodes`` itself comes from the venv's editable install, so edits to ``src/``
  take effect without a rebuild;
* ``LD_LIBRARY_PATH``: the workspace's ``lib`` (the typesupport libraries), then the venv's ``lib``;
* ``ROS_AUTOMATIC_DISCOVERY_RANGE``: ``LOCALHOST`` unless the user already set it (DDS on loopback).

:func:`ros_env` gives the environment for child processes (the Makefile exports it with
``eval "$(python -m spin_att_nodes.rosenv)"``); :func:`activate` sets it up inside a running
process (``spin_att_nodes.nodes`` calls it on import), so the node executables, ``spin-att`` and
pytest work without sourcing anything.

:func:`reserve_domain_id` gives a run (``spin-att graph``, one test) a ``ROS_DOMAIN_ID`` that no
other spin_att run on this machine holds, so concurrent runs never see each other's topics.
"""
from __future__ import annotations

import ctypes
import fcntl
import importlib.util
import os
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import IO

PACKAGES = ("spin_att_msgs", "tf2_msgs", "spin_att_nodes")
"""The colcon packages of the workspace (``tf2_msgs`` is built from ``vendor/`` where no ROS
distribution provides it, as here: it is not among the ROS wheels on the package index)."""
INTERFACE_PACKAGES = ("spin_att_msgs", "tf2_msgs")
"""Those with generated message modules and typesupport libraries."""


MAX_DOMAIN_ID = 101
"""Largest ROS_DOMAIN_ID used: above 101 the DDS ports reach Linux's ephemeral port range."""


class RosEnvError(RuntimeError):
    """The built workspace was not found; the message says where it was looked for."""


def workspace_install() -> Path:
    """The colcon install prefix of this checkout.

    ``$SPIN_ATT_WS_INSTALL`` if set; else, walking up from this file, the ``install`` directory
    this file is installed in (``install/spin_att_nodes/lib/...``) or ``<repo>/ros2_ws/install``
    (editable install from ``src/``).
    """
    override = os.environ.get("SPIN_ATT_WS_INSTALL")
    if override:
        return Path(override).resolve()
    here = Path(__file__).resolve()
    for parent in here.parents:
        if parent.name == "install" and (parent / "spin_att_msgs").is_dir():
            return parent
        if (parent / "ros2_ws").is_dir() and (parent / "src" / "spin_att_msgs").is_dir():
            return parent / "ros2_ws" / "install"
    return here.parents[3] / "ros2_ws" / "install"


def _python_dir() -> str:
    return f"python{sys.version_info.major}.{sys.version_info.minor}"


def _prepend(paths: list[str], current: str | None) -> str:
    existing = [p for p in (current or "").split(os.pathsep) if p]
    return os.pathsep.join(list(dict.fromkeys(paths + existing)))


def ros_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return ``base`` (default ``os.environ``) extended with the workspace environment.

    Raises:
        RosEnvError: when ``spin_att_msgs`` is not built (run ``make setup``).
    """
    env = dict(os.environ if base is None else base)
    install = workspace_install()
    msgs = install / "spin_att_msgs"
    if not (msgs / "lib").is_dir():
        raise RosEnvError(f"{msgs}: spin_att_msgs is not built; run `make setup` first")
    # the ROS 2 wheels live in the venv; on a ROS installation (no venv) it adds nothing
    venv = [Path(sys.prefix)] if sys.prefix != sys.base_prefix else []
    prefixes = [str(install / pkg) for pkg in PACKAGES if (install / pkg).is_dir()] + [str(v) for v in venv]
    built = [install / pkg for pkg in INTERFACE_PACKAGES if (install / pkg / "lib").is_dir()]
    site = [str(pkg / "lib" / _python_dir() / "site-packages") for pkg in built]
    libs = [str(pkg / "lib") for pkg in built] + [str(v / "lib") for v in venv]
    env["AMENT_PREFIX_PATH"] = _prepend(prefixes, env.get("AMENT_PREFIX_PATH"))
    env["CMAKE_PREFIX_PATH"] = _prepend(prefixes, env.get("CMAKE_PREFIX_PATH"))
    env["PYTHONPATH"] = _prepend([p for p in site if Path(p).is_dir()], env.get("PYTHONPATH"))
    env["LD_LIBRARY_PATH"] = _prepend(libs, env.get("LD_LIBRARY_PATH"))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


_PRELOAD = (
    "generator_c",
    "typesupport_c",
    "typesupport_cpp",
    "typesupport_introspection_c",
    "typesupport_introspection_cpp",
    "typesupport_fastrtps_c",
    "typesupport_fastrtps_cpp",
    "generator_py",
)


def activate() -> None:
    """Make the built ``spin_att_msgs`` importable by rclpy inside this process.

    The loader reads ``LD_LIBRARY_PATH`` only at process start, so this puts the generated
    Python package on ``sys.path``, extends ``os.environ`` (read at call time by the
    typesupport lookup and inherited by child processes) and preloads the typesupport libraries
    by absolute path, so later ``dlopen`` calls by soname find them. Idempotent. Called by
    ``spin_att_nodes.nodes`` before anything imports the message classes.

    Raises:
        RosEnvError: when ``spin_att_msgs`` is neither built here (run ``make setup``) nor
            importable from a sourced ROS environment.
    """
    try:
        env = ros_env()
    except RosEnvError:
        if importlib.util.find_spec("spin_att_msgs") is not None:  # e.g. a sourced merged install
            return
        raise
    for name in ("AMENT_PREFIX_PATH", "LD_LIBRARY_PATH", "PYTHONPATH", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        os.environ[name] = env[name]
    for entry in reversed(env["PYTHONPATH"].split(os.pathsep)):
        if entry and entry not in sys.path:
            sys.path.insert(0, entry)
    for pkg in INTERFACE_PACKAGES:
        lib = workspace_install() / pkg / "lib"
        for part in _PRELOAD:
            path = lib / f"lib{pkg}__rosidl_{part}.so"
            if path.is_file():
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)


def shell_exports(env: Mapping[str, str] | None = None) -> str:
    """``export NAME='value'`` lines for the workspace variables (used by the Makefile)."""
    full = ros_env(env)
    names = ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH")
    return "\n".join(f"export {n}='{full[n]}'" for n in names)


if __name__ == "__main__":
    print(shell_exports())


def reserve_domain_id(start: int | None = None) -> tuple[int, IO[bytes]]:
    """A ROS_DOMAIN_ID in 1..:data:`MAX_DOMAIN_ID` held by no other spin_att run on this machine.

    Tries the ids from ``start`` (default: derived from the pid) upwards and takes the first whose
    lock file (``<tmp>/spin_att_ros_domain_<id>.lock``) it can lock exclusively. The lock lasts as
    long as the returned file stays open (or the process lives): close it when the run is over.

    Raises:
        RosEnvError: every id is held.
    """
    first = (os.getpid() * 7919 if start is None else start - 1) % MAX_DOMAIN_ID
    for k in range(MAX_DOMAIN_ID):
        domain_id = 1 + (first + k) % MAX_DOMAIN_ID
        handle = open(Path(tempfile.gettempdir()) / f"spin_att_ros_domain_{domain_id}.lock", "ab")  # noqa: SIM115 (kept open: the lock lives as long as the handle)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain_id, handle
    raise RosEnvError(f"ROS_DOMAIN_ID: all of 1..{MAX_DOMAIN_ID} are held by other spin_att runs on this machine")
