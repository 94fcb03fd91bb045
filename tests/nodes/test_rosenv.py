"""rosenv: the workspace environment, computed from the checkout; nothing to source."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from spin_att_nodes.rosenv import RosEnvError, ros_env, shell_exports, workspace_install


def test_environment_prepends_the_workspace_and_keeps_the_users() -> None:
    msgs_lib = str(workspace_install() / "spin_att_msgs" / "lib")
    env = ros_env({"LD_LIBRARY_PATH": "/opt/x/lib", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert env["LD_LIBRARY_PATH"].split(os.pathsep)[0] == msgs_lib
    assert env["LD_LIBRARY_PATH"].split(os.pathsep)[-1] == "/opt/x/lib"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"  # the user's choice wins
    assert ros_env({})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    site = env["PYTHONPATH"].split(os.pathsep)
    assert Path(site[0], "spin_att_msgs", "msg").is_dir() and Path(site[1], "tf2_msgs", "msg").is_dir()
    assert str(workspace_install() / "spin_att_msgs") in env["AMENT_PREFIX_PATH"].split(os.pathsep)


def test_shell_exports_round_trip_through_bash() -> None:
    script = f"{shell_exports({})}\nprintf '%s\\n' \"$LD_LIBRARY_PATH\" \"$PYTHONPATH\""
    out = subprocess.run(["bash", "-c", script], capture_output=True, text=True, check=True, env={}).stdout
    want = ros_env({})
    assert out.splitlines() == [want["LD_LIBRARY_PATH"], want["PYTHONPATH"]]


def test_unbuilt_workspace_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SPIN_ATT_WS_INSTALL", str(tmp_path))
    with pytest.raises(RosEnvError, match=rf"{tmp_path}/spin_att_msgs: spin_att_msgs is not built; run `make setup`"):
        ros_env()


def test_fresh_process_without_environment_uses_the_messages() -> None:
    code = (
        "import spin_att_nodes.nodes\n"
        "from rclpy.serialization import serialize_message\n"
        "from spin_att_msgs.msg import RfBurst\n"
        "print(len(serialize_message(RfBurst(samples=[1, -1, 3]))))\n"
    )
    # as from a fresh shell (the ROS wheels' own bootstrap re-exec included)
    unset = ("LD_LIBRARY_PATH", "PYTHONPATH", "AMENT_PREFIX_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")
    env = {k: v for k, v in os.environ.items() if k not in unset}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) > 0


def test_reserved_domain_ids_are_private_until_released(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from spin_att_nodes import rosenv

    monkeypatch.setattr(rosenv.tempfile, "gettempdir", lambda: str(tmp_path))  # no other run's locks
    monkeypatch.setattr(rosenv, "MAX_DOMAIN_ID", 3)
    held = [rosenv.reserve_domain_id(start=2) for _ in range(3)]
    assert [d for d, _ in held] == [2, 3, 1]  # upwards from start, wrapping within 1..MAX
    with pytest.raises(RosEnvError, match=r"all of 1\.\.3 are held"):
        rosenv.reserve_domain_id(start=2)
    # another process sees the same locks
    probe = "import fcntl,sys; f=open(sys.argv[1],'ab'); fcntl.flock(f, fcntl.LOCK_EX|fcntl.LOCK_NB)"
    lock3 = str(tmp_path / "spin_att_ros_domain_3.lock")
    assert subprocess.run([sys.executable, "-c", probe, lock3], capture_output=True).returncode != 0
    held[1][1].close()
    assert subprocess.run([sys.executable, "-c", probe, lock3], capture_output=True).returncode == 0
    assert rosenv.reserve_domain_id(start=1)[0] == 3
