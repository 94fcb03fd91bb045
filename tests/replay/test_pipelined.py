"""Issue 14: ``run_process(..., worker=...)`` (stages in worker processes, ``pipeline/pipelined.py``)
writes the bag the sequential run writes, message for message in the same order, and its
failures end as the sequential run's do (a dropped message is one cause; a dead worker is a
clear error with the output finalized; a worker stage that needs a stage outside its process is
refused)."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import SMALL_BAG
from pipelined_stages import BurstCounter
from spin_att_nodes.io.bag import BagReader, BagWriter
from spin_att_nodes.pipeline.frames import FramesStage
from spin_att_nodes.pipeline.pipelined import PipelineError
from spin_att_nodes.pipeline.process import ProcessAborted, run_process
from spin_att_nodes.pipeline.registry import stages_from_file
from spin_att_nodes.pipeline.stage import Output


def _raw(bag: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(bag) as reader:
        return [(topic, t_ns, bytes(raw)) for topic, _, t_ns, raw in reader.raw_messages()]


@pytest.mark.parametrize("worker", [("tracker",), ("tracker+mag_hci",), ("tracker", "mag_hci")])
def test_stages_in_worker_processes_write_the_sequential_bag(processed_small: Path, ideal_params: Path,
                                                             tmp_path: Path, worker: tuple[str, ...]) -> None:
    result = run_process(SMALL_BAG, tmp_path / "pipelined", stages_from_file(ideal_params), worker=worker)
    names = [name for group in worker for name in group.split("+")]
    assert result.worker == names and result.complete and result.dropped == 0
    assert result.stage_cpu_s["tracker"] > 0.0 and result.stage_cpu_s["attitude"] > 0.0
    assert result.stage_cpu_s["mag_hci"] > 0.0
    assert result.worker_cpu_s >= sum(t for name, t in result.stage_cpu_s.items() if name in names)
    assert result.cpu_s >= sum(t for name, t in result.stage_cpu_s.items() if name not in names)
    assert 0.0 < result.main_wait_s < result.wall_s and 0.0 < result.worker_wait_s < len(worker) * result.wall_s
    fast, sequential = _raw(tmp_path / "pipelined"), _raw(processed_small)
    assert len(fast) == len(sequential) > 5000
    assert fast == sequential


@pytest.mark.parametrize("worker", [("diff_phase",), ("tracker", "diff_phase")])
def test_a_worker_stage_fed_by_a_stage_outside_its_process_is_refused(ideal_params: Path, tmp_path: Path,
                                                                      worker: tuple[str, ...]) -> None:
    with pytest.raises(PipelineError, match="stage diff_phase cannot run in the worker process: it takes the "
                                            "output of tracker, which runs outside it"):
        run_process(SMALL_BAG, tmp_path / "out", stages_from_file(ideal_params), worker=worker)
    assert not (tmp_path / "out").exists()


def test_a_stage_error_in_the_worker_costs_the_message_and_one_cause_as_in_one_process(tmp_path: Path) -> None:
    runs = {}
    for name, worker in (("one", ()), ("two", ("burst_counter",))):
        lines: list[str] = []
        result = run_process(SMALL_BAG, tmp_path / name, [BurstCounter(bad=3), FramesStage()], warn=lines.append,
                             worker=worker)
        runs[name] = (result.dropped, result.causes, lines, result.counts, _raw(tmp_path / name))
    assert runs["two"] == runs["one"]
    dropped, causes, lines, counts, _ = runs["two"]
    assert dropped == 1 and "burst_counter: /rf/bursts: message dropped: ValueError: burst 3 is bad" in lines
    assert counts["/burst_counter/count"] == counts["/rf/bursts"] - 1
    assert any(c.startswith(f"{counts['/rf/bursts'] - 1} x burst 1 seen") for c in causes)


@pytest.mark.parametrize("start_error", [False, True])
def test_each_stage_starts_before_its_first_message_and_a_failing_start_is_one_cause(tmp_path: Path,
                                                                                     start_error: bool) -> None:
    from spin_att_nodes.io.typestore import deserialize

    runs = {}
    for name, worker in (("one", ()), ("two", ("burst_counter",))):
        result = run_process(SMALL_BAG, tmp_path / name, [BurstCounter(bad=0, start_error=start_error), FramesStage()],
                             worker=worker)
        runs[name] = (result.causes, result.counts, _raw(tmp_path / name))
    assert runs["two"] == runs["one"]
    causes, counts, written = runs["one"]
    counted = [deserialize(raw, "std_msgs/msg/String").data for topic, _, raw in written if topic == "/burst_counter/count"]
    assert len(counted) == counts["/rf/bursts"] > 0
    assert all(c.split(" ")[1] == ("" if start_error else "started") for c in counted)
    assert ("1 x burst_counter: start failed: RuntimeError: no warm-up" in causes) is start_error


def test_an_input_message_that_does_not_decode_stops_the_run_where_the_sequential_run_stops(tmp_path: Path) -> None:
    """The worker alone deserializes the messages only it takes; one that does not decode there
    ends the run at that message, with the sequential run's error, output and counts."""
    bad = tmp_path / "bad"
    with BagReader(SMALL_BAG) as reader, BagWriter(bad) as writer:
        bursts = 0
        for topic, typename, t_ns, raw in reader.raw_messages():
            if topic == "/rf/bursts":
                bursts += 1
                raw = raw[:100] if bursts == 3 else raw
            writer.write_raw(topic, typename, raw, t_ns)
    runs = {}
    for name, worker in (("one", ()), ("two", ("burst_counter",))):
        with pytest.raises(ProcessAborted) as info:
            run_process(bad, tmp_path / name, [BurstCounter(bad=0), FramesStage()], worker=worker)
        runs[name] = (info.value.result.aborted, info.value.result.counts, _raw(tmp_path / name))
    assert runs["two"] == runs["one"]
    assert "SerdeError: spin_att_msgs/msg/RfBurst: cannot deserialize" in runs["one"][0]
    assert runs["one"][1]["/rf/bursts"] == 3 and runs["one"][1]["/burst_counter/count"] == 2


def test_a_dead_worker_is_one_clear_error_and_the_output_is_finalized(tmp_path: Path) -> None:
    with pytest.raises(ProcessAborted) as info:
        run_process(SMALL_BAG, tmp_path / "out", [BurstCounter(bad=2, die=True), FramesStage()], worker=("burst_counter",))
    assert "worker process of stage(s) burst_counter died (exit status 3)" in str(info.value)
    assert "finalized and readable" in str(info.value)
    written = _raw(tmp_path / "out")  # readable: finalized
    # the reply to burst 1 may die unsent with the worker; nothing after burst 2 was written
    assert sum(topic == "/burst_counter/count" for topic, _, _ in written) <= 1
    assert sum(topic == "/rf/bursts" for topic, _, _ in written) <= 1


def test_the_worker_numbers_outputs_right_when_earlier_ones_are_gone() -> None:
    """The worker refers to an output by its place in the reply, found by object identity: an
    output handed on and dropped must not lend its identity (and so its place) to a later one
    (seen with tracker,mag_hci in the worker on the 60 s flight: /tf in a different order)."""
    from spin_att_nodes.io.typestore import msg_type
    from spin_att_nodes.pipeline.pipelined import _EventLog

    log = _EventLog()
    for k in range(50):
        msg = msg_type("std_msgs/msg/String")(data=str(k))
        log.sink(Output("/x", "std_msgs/msg/String", msg, k))
        assert log.ref(msg) == k
        del msg  # the cascade is done with it
    assert len(log.take()) == 50


class _FakePipe:
    """A :class:`Pipelined` stand-in recording the calls ``pipelined_messages`` makes."""

    lead_topics = {"/a"}

    def __init__(self) -> None:
        self.calls: list[str] = []

    def send(self, topic: str, typename: str, raw: bytes, t_ns: int) -> None:
        self.calls.append(f"send {t_ns}")

    def send_finish(self) -> None:
        self.calls.append("finish")

    def reply(self) -> dict[int, list[tuple[object, ...]]]:
        self.calls.append("reply")
        return {0: []}


def test_the_end_of_stream_request_goes_out_as_soon_as_the_input_is_read_and_not_after_a_read_error() -> None:
    """The worker finishes its stages while this process handles the replies still pending."""
    from spin_att_nodes.pipeline.pipelined import pipelined_messages

    pipe = _FakePipe()
    read = [(item.t_ns, len(replies)) for item, replies in
            pipelined_messages(iter([("/a", "t", k, b"x") for k in range(3)]), [pipe], lambda topic: True)]
    assert read == [(0, 1), (1, 1), (2, 1)]
    assert pipe.calls == ["send 0", "send 1", "send 2", "finish", "reply", "reply", "reply"]

    def broken() -> Iterator[tuple[str, str, int, bytes]]:
        yield "/a", "t", 0, b"x"
        raise OSError("disk gone")

    pipe = _FakePipe()
    with pytest.raises(OSError, match="disk gone"):
        for _ in pipelined_messages(broken(), [pipe], lambda topic: True):
            pass
    assert pipe.calls == ["send 0", "reply"]


def test_an_input_bag_that_does_not_open_stops_the_worker_at_once(tmp_path: Path) -> None:
    """The worker is forked before the bags open (its stages warm up meanwhile); a bag that does
    not open is the one-line error and leaves no worker behind."""
    import multiprocessing

    from spin_att_nodes.io.bag import BagError

    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"not a finalized bag: metadata\.yaml is missing"):
        run_process(tmp_path / "empty", tmp_path / "out", [BurstCounter(bad=0), FramesStage()], worker=("burst_counter",))
    assert not multiprocessing.active_children()
    assert not (tmp_path / "out").exists()



def test_a_worker_started_ahead_of_its_stages_writes_the_sequential_bag(processed_small: Path, ideal_params: Path,
                                                                       tmp_path: Path) -> None:
    """``spin-att process`` starts its worker before it builds the stages (``Pipelined.ahead``:
    the tracker's loading overlaps the start-up); handed the stages later, it writes the bag the
    sequential run writes. A worker started for a group with no stage in the run is not used and
    closes at once."""
    import multiprocessing

    from spin_att_nodes.pipeline.pipelined import Pipelined

    with Pipelined.ahead("tracker") as tracker, Pipelined.ahead("mag_hci") as unused:
        result = run_process(SMALL_BAG, tmp_path / "ahead", stages_from_file(ideal_params), worker=("tracker",),
                             ahead={"tracker": tracker, "mag_hci": unused})
        assert result.worker == ["tracker"] and result.complete and result.dropped == 0
        assert result.stage_cpu_s["tracker"] > 0.0
    assert not multiprocessing.active_children()
    assert _raw(tmp_path / "ahead") == _raw(processed_small)


def test_a_worker_started_ahead_takes_its_stages_once(tmp_path: Path) -> None:
    from spin_att_nodes.pipeline.pipelined import Pipelined

    stages = [BurstCounter(bad=0), FramesStage()]
    with Pipelined.ahead("burst_counter") as pipe:
        pipe.attach(stages, {0})
        with pytest.raises(RuntimeError, match="the worker has its stages already"):
            pipe.attach(stages, {0})


def test_a_worker_started_ahead_that_dies_is_one_clear_error_and_the_output_is_finalized(tmp_path: Path) -> None:
    from spin_att_nodes.pipeline.pipelined import Pipelined

    with Pipelined.ahead("burst_counter") as pipe, pytest.raises(ProcessAborted) as info:
        run_process(SMALL_BAG, tmp_path / "out", [BurstCounter(bad=2, die=True), FramesStage()],
                    worker=("burst_counter",), ahead={"burst_counter": pipe})
    assert "worker process of stage(s) burst_counter died (exit status 3)" in str(info.value)
    assert "finalized and readable" in str(info.value)
    assert sum(topic == "/rf/bursts" for topic, _, _ in _raw(tmp_path / "out")) <= 1


def test_a_worker_that_is_never_given_stages_stops_when_closed() -> None:
    """A run that fails before its stages exist (a bad parameter file) closes the workers it
    started ahead: at once (terminated mid-loading) or after their loading."""
    import multiprocessing

    from spin_att_nodes.pipeline.pipelined import Pipelined

    for at_once in (True, False):
        pipe = Pipelined.ahead("tracker")
        pipe.close(at_once=at_once)
        assert not pipe._proc.is_alive()
    assert not multiprocessing.active_children()
