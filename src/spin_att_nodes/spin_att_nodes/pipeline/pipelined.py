"""Pipeline parallelism for ``spin-att process``: groups of stages in worker OS processes.

The graph runs each node in its own process; ``process`` runs the same stages in one, which on
2 cores leaves one idle. Here groups of stages (by default one worker with the tracker,
``cli/process.WORKER_STAGES``) run in worker processes and the rest in this one, connected by queues of
serialized CDR messages, as the graph's nodes are by DDS: a worker gets the bag bytes of its
inputs and sends back the bytes of its outputs, which this process writes as they are and
deserializes for its own stages. The stages see the same bytes as in the graph. An input
message only workers take is deserialized there only; one that does not decode comes back as an
``("error", exc)`` event, raised here when the run reaches it, as the sequential run would.
A worker group takes nothing from a stage outside it (:func:`worker_split`), so the workers
never wait on each other, and the operating system spreads the processes over the cores as
their work comes (the tracker's bursts, a batch to solve).

The output is the sequential run's, message for message and in the same order (not only per
topic): each worker runs the sequential cascade (:class:`Chain`)
of the graph, with every stage it does not own replaced by a proxy that records the call it
gets; for every input message it sends back, per own stage that takes the message, what
happened in order, as events (an output written, a message or output to feed to a stage here, a
warning line), and this process replays them stage by stage in the graph's order, feeding its
own stages in between, so every call happens in the sequential run's order. The end of stream
likewise: each worker finishes its own stages (in graph order, each one's events a reply of its
own) while this process finishes the others in graph order, replaying a worker stage's finish
when it gets there. The workers work ahead by up to :data:`WINDOW` input messages (and
:data:`WINDOW_BYTES`: several seconds of flight, so that no process waits on another's slow
messages, a burst to track or a batch to solve); this process waits for a message's events only
when it reaches that message. Requests and replies travel in batches of up to :data:`BATCH`
messages (a queue round trip costs more than most messages' work); a batch is sent whenever this
process is about to wait, and at once for a large message (a burst), so a worker never idles on
a batch being filled. ``spin-att process`` starts its workers before it builds the stages
(:meth:`Pipelined.ahead`, then :meth:`Pipelined.attach`), so that a worker's one-off loading
(the tracker's compiled kernels) overlaps the start-up here. Per-stage wall and CPU times are measured where each stage runs (the
workers' come back with their end-of-stream replies), and so are the wall seconds each process
waited for the other.
"""
from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from spin_att_nodes.io.typestore import deserialize, serialize, typestore
from spin_att_nodes.pipeline.causes import CauseLog
from spin_att_nodes.pipeline.stage import Output, Stage

WINDOW = 1024
"""Input messages the worker may be ahead of this process (with :data:`WINDOW_BYTES`, bounds the
memory both hold): about 8 s of the default flight's worker inputs."""
WINDOW_BYTES = 48 << 20
"""Bytes of input messages the worker may be ahead of this process (about 180 bursts)."""
BATCH = 16
"""Input messages sent to the worker in one request (its replies come back in the same batches)."""
SEND_AT_ONCE_BYTES = 64 << 10
"""A message at least this large (a burst) is sent with its batch at once."""
POLL_S = 1.0
"""How often a wait for the worker checks that it is still alive, s."""

Event = tuple[Any, ...]
"""``("out", topic, typename, cdr, log_time_ns)``: an output to write; ``("feed", j, k)``: feed
stage j here with the k-th output of this reply (k None: the input message); ``("warn", line)``: a
warning line; ``("drop",)``: an input message a stage dropped; ``("times", wall_s, cpu_s,
process_cpu_s, idle_s)``: the worker's stage times, its own CPU time and the wall seconds it
waited for requests (its last reply, under :data:`TIMES`); ``("error", exc)``: the input message
did not deserialize (the only event of its reply, under :data:`ERROR`)."""

Reply = dict[int, list[Event]]
"""A worker's reply to one input message (own stage index -> the events of feeding it the message,
for each own stage that takes it) or to one own stage's finish (its index -> the events)."""

ERROR = -1
"""The key of a reply to an input message that did not deserialize."""
TIMES = -2
"""The key of a worker's last reply (its times)."""


class PipelineError(ValueError):
    """The stages asked for in a worker take input from a stage outside it."""


@dataclass
class Remote:
    """A stage that runs elsewhere: its name and topics only. In the worker its calls become
    events (:class:`_Proxy`); in this process it stands for a worker stage and is never fed."""

    name: str
    input_topics: dict[str, str]
    output_topics: dict[str, str]

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        return []

    def finish(self) -> list[Output]:
        return []


def remote(stage: Stage, inputs: bool = True) -> Remote:
    """The :class:`Remote` of ``stage`` (``inputs`` False: with no input topics)."""
    return Remote(stage.name, dict(stage.input_topics) if inputs else {}, dict(stage.output_topics))


class _Proxy:
    """In the worker: a stage of the main process; each call is recorded as an event."""

    def __init__(self, index: int, stage: Remote, log: _EventLog) -> None:
        self.index, self.name, self.log = index, stage.name, log
        self.input_topics, self.output_topics = stage.input_topics, stage.output_topics

    def on_message(self, topic: str, msg: Any, log_time_ns: int) -> list[Output]:
        self.log.events.append(("feed", self.index, self.log.ref(msg)))
        return []

    def finish(self) -> list[Output]:  # a worker finishes its own stages only
        return []


def used_groups(present: Collection[str], groups: Sequence[str]) -> list[str]:
    """The groups (stage names joined by ``+``) that hold a stage of ``present``; none when they
    hold every one (then everything runs in one process)."""
    names = set(present)
    if names <= {name for group in groups for name in group.split("+")}:
        return []
    return [group for group in groups if names & set(group.split("+"))]


def worker_split(stages: Sequence[Stage], groups: Sequence[str]) -> dict[str, set[int]]:
    """The indices of the stages of each group (stage names joined by ``+``; those present, empty
    groups left out), each group checked to take nothing from a stage outside it.

    Raises:
        PipelineError: a named stage consumes the output of a stage outside its group.
    """
    out = {}
    for group in groups:
        names = group.split("+")
        inside = {i for i, s in enumerate(stages) if s.name in names}
        outside = {t: s.name for i, s in enumerate(stages) if i not in inside for t in s.output_topics}
        for i in sorted(inside):
            fed = sorted({outside[t] for t in stages[i].input_topics if t in outside})
            if fed:
                raise PipelineError(f"stage {stages[i].name} cannot run in the worker process: it takes the output of "
                                    f"{', '.join(fed)}, which runs outside it")
        if inside:
            out[group] = inside
    return out


class WorkerDied(RuntimeError):
    """The worker process ended without answering (killed, out of memory)."""


@dataclass
class StageTimes:
    """Wall and CPU seconds spent in each stage's ``on_message`` and ``finish`` calls.

    CPU seconds are the process's (all its threads) during the call: a stage's own helper threads
    count (the tracker tracks on threads); so does whatever else runs in that process meanwhile
    (a queue's feeder thread, another stage's warm-up thread: little)."""

    wall_s: dict[str, float] = field(default_factory=dict)
    cpu_s: dict[str, float] = field(default_factory=dict)

    def timed(self, name: str, call: Callable[..., Any], *args: Any) -> Any:
        """``call(*args)``, its time added to stage ``name``."""
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return call(*args)
        finally:
            self.wall_s[name] = self.wall_s.get(name, 0.0) + time.perf_counter() - t0
            self.cpu_s[name] = self.cpu_s.get(name, 0.0) + time.process_time() - c0


class Chain:
    """The stages in graph order; outputs cascade downstream and into ``sink``: the sequential
    run of ``spin-att process``, and of each worker here (the stages it does not own as proxies).

    ``times`` (optional) accumulates each stage's call times.
    """

    def __init__(self, stages: Sequence[Stage], sink: Callable[[Output], None], causes: Any,
                 times: StageTimes | None = None):
        self.stages = list(stages)
        self.sink = sink
        self.causes = causes
        self.dropped = 0
        self.times = times if times is not None else StageTimes()

    def feed(self, index: int, topic: str, msg: Any, log_time_ns: int) -> None:
        """Hand one message to stage ``index`` and cascade what it returns."""
        stage = self.stages[index]
        try:
            outputs = self.times.timed(stage.name, stage.on_message, topic, msg, log_time_ns)
        except Exception as exc:  # as StageNode: one cause, the message is dropped
            self.dropped += 1
            self.causes.warn(f"{stage.name}: {topic}: message dropped: {type(exc).__name__}: {exc}")
            return
        finally:
            self.causes.drain(stage)
        self.cascade(index, outputs)

    def finish(self, index: int) -> None:
        """End of stream for stage ``index``."""
        stage = self.stages[index]
        try:
            outputs = self.times.timed(stage.name, stage.finish)
        except Exception as exc:
            self.causes.warn(f"{stage.name}: finish failed: {type(exc).__name__}: {exc}")
            return
        finally:
            self.causes.drain(stage)
        self.cascade(index, outputs)

    def cascade(self, start: int, outputs: list[Output]) -> None:
        """Write ``outputs`` and feed them to the stages after ``start`` that consume them."""
        for out in outputs:
            self.sink(out)
            for j in range(start + 1, len(self.stages)):
                if out.topic in self.stages[j].input_topics:
                    self.feed(j, out.topic, out.msg, out.log_time_ns)


def start_stages(stages: Sequence[Any], causes: CauseLog) -> None:
    """Call each stage's optional ``start()`` (a warm-up before its first message, e.g. loading its
    compiled kernels on a thread of its own), once: in the main process when the first message has
    been read, before any stage is fed (after the workers' forks, which a running thread would make
    unsafe, and off the bag's opening, which the threads would slow), in a worker before it waits
    for its first request. One that raises is a warning cause; the run goes on (the stage works
    without its warm-up)."""
    for stage in stages:
        start = getattr(stage, "start", None)
        if callable(start):
            try:
                start()
            except Exception as exc:
                causes.warn(f"{stage.name}: start failed: {type(exc).__name__}: {exc}")


class _EventLog(CauseLog):
    """The worker's sink, cause log and forward hook: everything becomes an event, in order
    (the warning lines are counted by the main process's :class:`CauseLog` when replayed)."""

    def __init__(self) -> None:
        super().__init__(print)
        self.events: list[Event] = []
        self._index: dict[int, int] = {}  # id(output message) -> its place among this reply's outputs
        self._kept: list[Any] = []  # those messages, alive until the reply is sent: no id is reused

    def sink(self, out: Output) -> None:
        self._index[id(out.msg)] = len(self._kept)
        self._kept.append(out.msg)
        self.events.append(("out", out.topic, out.typename, serialize(out.msg, out.typename), out.log_time_ns))

    def ref(self, msg: Any) -> int | None:
        """The place of output message ``msg`` in this reply; None for the input message."""
        return self._index.get(id(msg))

    def warn(self, line: str) -> None:
        self.events.append(("warn", line))

    def take(self) -> list[Event]:
        events, self.events, self._index, self._kept = self.events, [], {}, []
        return events


def _next_request(requests: Any, parent_pid: int) -> Any:
    """The next request (None: stop, also when the parent is gone), waiting for it."""
    while True:
        try:
            return requests.get(timeout=POLL_S)
        except queue.Empty:
            if os.getppid() != parent_pid:  # the parent was killed: nobody is waiting
                return None


def _worker(stages: Sequence[Stage | Remote] | None, requests: Any, replies: Any, parent_pid: int,
            preload: Collection[str] = ()) -> None:
    """A worker process: the graph's cascade with the other stages as proxies; answers each
    request with its replies. Started ahead of its stages (``stages`` None), it starts the
    one-off loading of the stages named in ``preload`` on a thread and waits for its stages (a
    ``("stages", graph)`` request, :meth:`Pipelined.attach`); a stage's own warm-up waits for
    that loading where it needs it (the tracker's first burst)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop (Ctrl-C reaches both)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler: terminate() stops it
    if stages is None:  # the loading on a thread: the first messages (ephemerides) need none of it
        from spin_att_nodes.pipeline.registry import preload_stages
        from spin_att_nodes.pipeline.warm_up import WarmUp

        WarmUp(lambda: preload_stages(preload), "worker-preload")
        request = _next_request(requests, parent_pid)
        if request is None:
            return
        stages = request[1]
    log = _EventLog()
    times = StageTimes()
    chain = Chain([_Proxy(i, s, log) if isinstance(s, Remote) else s for i, s in enumerate(stages)],
                   log.sink, log, times=times)
    own = [i for i, s in enumerate(stages) if not isinstance(s, Remote)]
    start_stages([stages[i] for i in own], log)  # a warning here goes out with the first reply
    idle_s = 0.0
    while True:
        t0 = time.perf_counter()
        request = _next_request(requests, parent_pid)
        idle_s += time.perf_counter() - t0
        if request is None:
            return
        if request[0] == "msgs":
            replies.put([_worker_message(chain, own, log, *message) for message in request[1]])
        else:  # end of stream: each own stage's finish is a reply of its own, sent as it is done
            for i in own:
                chain.finish(i)
                replies.put([{i: log.take()}])
            names = {stages[i].name for i in own}
            replies.put([{TIMES: [("times", {k: v for k, v in times.wall_s.items() if k in names},
                                   {k: v for k, v in times.cpu_s.items() if k in names}, time.process_time(), idle_s)]}])


def _worker_message(chain: Any, own: Sequence[int], log: _EventLog, topic: str, typename: str, raw: bytes,
                    t_ns: int) -> Reply:
    """A worker's reply to one input message (``{ERROR: [("error", exc)]}`` if it does not deserialize)."""
    try:
        msg = deserialize(raw, typename)
    except Exception as exc:  # raised by this process when it reaches the message
        return {ERROR: [("error", exc)]}
    reply: Reply = {}
    for i in own:
        if topic in chain.stages[i].input_topics:
            dropped = chain.dropped
            chain.feed(i, topic, msg, t_ns)
            reply[i] = log.take() + [("drop",)] * (chain.dropped - dropped)
    return reply


@dataclass
class Read:
    """One input message as read; ``msg`` once deserialized here (:meth:`message`), ``error`` if
    that failed (here or in the worker)."""

    topic: str
    typename: str
    t_ns: int
    raw: bytes
    workers: tuple[int, ...] = ()
    """The workers (their places in the list of :class:`Pipelined`) that take it."""
    msg: Any = None
    error: BaseException | None = None

    def message(self) -> Any:
        """The deserialized message (deserialized on the first call)."""
        if self.msg is None:
            self.msg = deserialize(self.raw, self.typename)
        return self.msg


class Pipelined:
    """A worker process running the stages at ``inside`` (a group of :func:`worker_split`) and
    the queues to it (a context manager).

    :meth:`ahead` starts the process before the stages exist (:meth:`attach` then hands them
    over), so that its one-off loading (numba, the tracker's kernels: ~0.7 s) runs while this
    process is still starting up (building its stages, opening the bags) instead of after the
    fork, when the first burst would wait for it."""

    def __init__(self, stages: Sequence[Stage] | None, inside: Collection[int] = (),
                 preload: Collection[str] = ()) -> None:
        """Start the worker of ``stages`` at ``inside``; ``stages`` None: a worker that loads
        what the stages named in ``preload`` need and waits for :meth:`attach`."""
        self.lead: list[Stage] = []
        self.lead_topics: set[str] = set()
        graph = self._group(stages, inside) if stages is not None else None
        # fork when no other thread runs here (no re-import: starts at once), else spawn (fork is
        # unsafe with threads); the feeder threads of an earlier run's queues do not count
        others = [t for t in threading.enumerate() if t is not threading.current_thread() and t.name != "QueueFeederThread"]
        ctx: Any = multiprocessing.get_context("spawn" if others else "fork")
        typestore()  # built before the fork, so that the workers share it (0.2 CPU s each otherwise)
        self._requests = ctx.Queue()
        self._replies = ctx.Queue()
        self._proc = ctx.Process(target=_worker, name="spin-att-process-worker", daemon=True,
                                 args=(graph, self._requests, self._replies, os.getpid(), tuple(preload)))
        self._proc.start()
        self._outbox: list[tuple[str, str, bytes, int]] = []
        self._inbox: deque[Reply] = deque()
        self._finish_sent = self._stopped = False
        self.wait_s = 0.0
        """Wall seconds this process waited for the worker's replies."""

    @classmethod
    def ahead(cls, group: str) -> Pipelined:
        """A worker for the stages of ``group`` (names joined by ``+``) started now, before they
        are built: it runs their classes' ``preload()`` (``registry.preload_stages``) and waits
        for :meth:`attach`. Call it where no other thread runs (it forks)."""
        return cls(None, preload=group.split("+"))

    def _group(self, stages: Sequence[Stage], inside: Collection[int]) -> list[Stage | Remote]:
        self.lead = [s for i, s in enumerate(stages) if i in inside]
        self.lead_topics = {t for s in self.lead for t in s.input_topics}
        # the cascade feeds the proxies of this process's stages; another worker's never (its
        # group takes nothing from outside it), and the worker feeds an input message to its own only
        return [s if i in inside else remote(s) for i, s in enumerate(stages)]

    def attach(self, stages: Sequence[Stage], inside: Collection[int]) -> Pipelined:
        """Hand a worker started :meth:`ahead` its stages (pickled: each stage as built, before
        its first message); returns the worker.

        Raises:
            RuntimeError: the worker has its stages already.
        """
        if self.lead:
            raise RuntimeError("pipelined: the worker has its stages already")
        self._requests.put(("stages", self._group(stages, inside)))
        return self

    def __enter__(self) -> Pipelined:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.close(at_once=exc_type is not None)

    def stop(self) -> None:
        """Tell the worker to exit once it has answered everything (once; :meth:`close` waits for it)."""
        if not self._stopped:
            self._requests.put(None)
            self._stopped = True

    def close(self, at_once: bool = False) -> None:
        """Stop the worker (at once if it is still busy, or with ``at_once``: an error stops the run)."""
        if self._proc.is_alive() and not at_once:
            self.stop()
            self._proc.join(timeout=2.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=2.0)
        for q in (self._requests, self._replies):  # nobody reads them any more: do not wait to flush
            q.cancel_join_thread()
            q.close()

    def send(self, topic: str, typename: str, raw: bytes, t_ns: int) -> None:
        """Queue one input message for the worker (sent with its batch: full, large, or :meth:`reply`)."""
        self._outbox.append((topic, typename, raw, t_ns))
        if len(self._outbox) >= BATCH or len(raw) >= SEND_AT_ONCE_BYTES:
            self.flush()

    def flush(self) -> None:
        """Send the queued input messages."""
        if self._outbox:
            self._requests.put(("msgs", self._outbox))
            self._outbox = []

    def send_finish(self) -> None:
        """Ask for the end-of-stream reply (once; it comes after the replies to every message sent)."""
        if not self._finish_sent:
            self.flush()
            self._requests.put(("finish",))
            self._finish_sent = True

    def reply(self) -> Reply:
        """The oldest reply not taken (to a message, a stage's finish, or the last: :data:`TIMES`;
        waits, after sending what is queued; :class:`WorkerDied` if the worker died)."""
        if not self._inbox:
            self.flush()
            t0 = time.perf_counter()
            try:
                while not self._inbox:
                    try:
                        self._inbox.extend(self._replies.get(timeout=POLL_S))
                    except queue.Empty:
                        if not self._proc.is_alive():
                            raise WorkerDied(f"the worker process of stage(s) {', '.join(s.name for s in self.lead)} "
                                             f"died (exit status {self._proc.exitcode})") from None
            finally:
                self.wait_s += time.perf_counter() - t0
        return self._inbox.popleft()


def pipelined_messages(
    messages: Iterator[tuple[str, str, int, bytes]], pipes: Sequence[Pipelined], wanted: Callable[[str], bool],
) -> Iterator[tuple[Read, list[Reply]]]:
    """Yield each input message (``wanted`` topics) with the replies of the workers that take it
    (in the order of :attr:`Read.workers`), in bag order.

    The workers get a message's bytes as soon as it is read, up to :data:`WINDOW` messages and
    :data:`WINDOW_BYTES` ahead; a message no worker takes comes with no replies. Once the input
    is read whole, the end-of-stream requests go out at once (:meth:`Pipelined.send_finish`), so
    that the workers finish their stages while this process handles the messages still pending
    (their replies come first; a read error sends none). A message that cannot be deserialized
    (in a worker) is yielded with its ``error`` (raised by the caller at that point, after
    everything before it, as the sequential run would).
    """
    pending: deque[Read] = deque()
    in_flight = in_flight_bytes = 0

    def ready() -> tuple[Read, list[Reply]]:
        nonlocal in_flight, in_flight_bytes
        item = pending.popleft()
        if not item.workers:
            return item, []
        in_flight -= 1
        in_flight_bytes -= len(item.raw)
        replies = [pipes[w].reply() for w in item.workers]
        for reply in replies:
            if ERROR in reply:
                item.error = reply[ERROR][0][1]
                return item, []
        return item, replies

    try:
        for topic, typename, t_ns, raw in messages:
            if not wanted(topic):
                continue
            item = Read(topic, typename, t_ns, raw, tuple(w for w, pipe in enumerate(pipes) if topic in pipe.lead_topics))
            for w in item.workers:
                pipes[w].send(topic, typename, raw, t_ns)
            if item.workers:
                in_flight += 1
                in_flight_bytes += len(raw)
            pending.append(item)
            while pending and (in_flight >= WINDOW or in_flight_bytes >= WINDOW_BYTES or not pending[0].workers):
                yield ready()
    except Exception:
        while pending:  # what was read before a read error is handled first
            yield ready()
        raise
    for pipe in pipes:
        pipe.send_finish()
    while pending:
        yield ready()
