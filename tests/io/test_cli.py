"""`spin-att`: the installed script's --help from any directory; `info` and `recover` in-process."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from spin_att_nodes.cli import main
from spin_att_nodes.cli.info import format_time
from spin_att_nodes.io.gpstime import gps_to_ros_ns

SPIN_ATT = Path(sys.executable).parent / "spin-att"


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_LIBRARY_PATH", "AMENT_PREFIX_PATH")}
    return subprocess.run([str(SPIN_ATT), *args], capture_output=True, text=True, timeout=60, cwd=cwd,
                          env={**env, "CI": "true"})


def test_help_lists_subcommands_from_any_directory(tmp_path: Path) -> None:
    result = _run("--help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    for command in ("info", "recover"):
        assert f"    {command} " in result.stdout


def test_info_prints_topics_types_counts_and_span(sample_bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(sample_bag)]) == 0
    out = capsys.readouterr().out
    assert "messages:  200" in out
    # sample bag: starts at GPS 1.4e9 s = 2024-05-17 16:53:20 GPS = 16:53:02 UTC, 199 messages 1 ms apart
    assert "time base: ROS time, UTC on the Unix epoch (GPS - UTC = 18 s, from IERS leap-seconds.list" in out
    assert "start:     2024-05-17 16:53:02.000000000 UTC = GPS week 2314, 492800.000000000 s" in out
    assert "end:       2024-05-17 16:53:02.199000000 UTC" in out
    assert "duration:  0.199000000 s" in out
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines() if line.startswith("/")}
    assert len(rows) == 10
    assert rows["/rf/bursts"] == ["20", "spin_att_msgs/msg/RfBurst"]
    assert rows["/mag/field"] == ["20", "sensor_msgs/msg/MagneticField"]


def test_info_on_a_damaged_bag_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "bag.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    assert main(["info", str(tmp_path / "bag")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"spin-att: error: {tmp_path / 'bag'}: not a finalized bag")


def test_recover_without_mcap_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["recover", str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"spin-att: error: {tmp_path}: no .mcap file to recover\n"


def test_format_time_week_rollover() -> None:
    # GPS week 2048 started 2019-04-07 00:00:00 GPS = 2019-04-06 23:59:42 UTC (GPS - UTC = 18 s)
    assert format_time(gps_to_ros_ns(2048 * 604_800 * 1_000_000_000 + 5)) == (
        "2019-04-06 23:59:42.000000005 UTC = GPS week 2048, 0.000000005 s"
    )


@pytest.mark.parametrize("script", ["installed", "module"])
def test_process_exits_at_once_with_its_output_whole_and_its_lines_flushed(tmp_path: Path, script: str) -> None:
    """``process`` skips the interpreter's teardown (``cli.console_main``): the status, the summary
    on stdout, the warnings on stderr and a finalized, complete bag are all still there."""
    from spin_att_nodes.io.bag import check_bag

    bag = Path(__file__).resolve().parents[2] / "bags" / "mica_small"
    out = tmp_path / "out"
    args = ("process", str(bag), str(out), "--stages", "tracker,diff_phase")
    if script == "installed":
        result = _run(*args)
    else:
        result = subprocess.run([sys.executable, "-m", "spin_att_nodes.cli", *args], capture_output=True, text=True,
                                timeout=120, env={**os.environ, "CI": "true"})
    assert result.returncode == 0, result.stderr
    assert f"{out}: " in result.stdout and "  /gnss/diff_phase: " in result.stdout
    assert result.stdout.splitlines()[-1].startswith("  /truth/tracks: ")  # the last topic: all flushed
    assert "process: " in result.stderr  # the progress lines (CI=true)
    problems, _ = check_bag(out)
    assert problems == []
