"""One robot's process: its task's control cycle, and a thin Zenoh driver around its member.

Two threads share the board under one lock. The control thread runs the task's cycle
as fast as the body answers (a simulated body prefetches each cycle's readings before
the lock is taken, and the lock is let go while it moves, so a cycle holds it only for
the thinking). The asyncio loop thread carries the network: it feeds what
Zenoh delivers and the clock to the :class:`~collective.member.Member` (pure: intake,
ring, publishing, answers) and carries out what the member says (puts, fetches, log
lines), sleeping until the ring's next deadline or the next sample, whichever comes
first.

The network goes first. A cycle is all Python and would keep the interpreter (and, with
several robots on a few cores, the processor) from the thread a token arrives on: the
interpreter switches threads more often than its default, and with a simulated body the
control thread runs at a lower scheduling priority (see SWITCH_INTERVAL, CONTROL_NICE),
so that a robot busy mapping hands the token on about as fast as an idle one
(``collective bench ring``).

The process is composed by the command line (:func:`run_robot`): the task, the body and
the Zenoh session are handed in, so the same node runs a simulated body, a BrainStem on
a serial port, or any task.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from collective.blackboard import Entry
from collective.body import FAULT_AFTER, Body, BodyError, BodyInterrupted, BodySpec, MoveResult
from collective.heading import Heading
from collective.member import Ask, Intake, Member, Output, Put, Say, ring_first
from collective.priority import BACKGROUND_NICE, lower_priority
from collective.ring import IN_FLIGHT, Ring
from collective.robot_config import PARENT_ENV, RobotConfig
from collective.task import RobotSetup, Task, done_reason
from collective.text import count, failure
from collective.transport.bridge import INBOX_LIMIT, Inbox
from collective.transport.codec import encode_entry
from collective.transport.keys import TeamKeys, kind_of
from collective.transport.link import Sample, TeamLink, TransportError, held_elsewhere

log = logging.getLogger(__name__)
#: How long a starting robot waits to hear from its teammates before it goes on with
#: those it heard; once one has answered, the others get :data:`STRAGGLER_WAIT` more.
PEER_WAIT = 3.0
STRAGGLER_WAIT = 0.5
#: How long stopping waits for the control thread (a body call is interrupted, not awaited).
STOP_WAIT = 1.0
#: A sample that only wakes the loop (the control thread wrote something worth a turn).
_WAKE = Sample("", b"", "wake")
#: How much lower the control thread's scheduling priority is than the network's, for a
#: robot whose body is a simulated one: a token's arrival preempts thinking, in this
#: robot and in its teammates on the same machine. A body that times its own motions (a
#: BrainStem's drive pulses) keeps the control thread's priority.
CONTROL_NICE = BACKGROUND_NICE
#: How many leases a starting robot waits for a token of its own id to lapse (one a killed
#: process left) before it takes the token for a second process of that id, and refuses.
TWIN_PATIENCE = 3
#: A robot with a simulated body gets ready for its turn over the last 1/READY_SHARE of
#: the ring's rotation (``live robots // READY_SHARE`` hops ahead; not at all with fewer
#: live): it takes teammates' entries in on the network loop, and starts no new
#: cycle until the turn is over (at most READY_WAIT per cycle, so a stalled ring does
#: not stop it). A thread holding the interpreter cannot hand it over while the
#: processor runs somebody else's: a cycle running when the token came, at its lower
#: priority, kept the turn waiting (a lower priority still, nice 19, made eight mapping
#: robots' rotation longer, 49 against 40 ms). How much getting ready gains depends on
#: how crowded the processor is (``collective bench ring``, docs/scaling.md): on a
#: crowded one it took that rotation from 36-43 to 29-36 ms, on a quieter one it made
#: no difference.
READY_SHARE = 4
READY_WAIT = 0.05
#: The interpreter's thread switch interval in a robot process (default 5 ms): how long a
#: thread that Zenoh wakes with a token may wait for a CPU-bound cycle to let it run.
SWITCH_INTERVAL = 0.001
#: How long a teammate's entry may wait for the control thread to take it in, for a robot
#: whose body is a simulated one; after that (a long motion, a starved or finished control
#: thread) the network loop takes it in. Every turn puts a dozen entries on the wire, and
#: taking them in costs each teammate about as much processor as the holder's whole turn:
#: done by every network loop as they came, on a few cores, all the teammates woke at once
#: and took the processor the holder needed. The control threads take them in at their
#: lower priority, at the start of each cycle; only the robot whose turn is next (and the
#: holder) takes them in on the network loop, so its turn does not wait on them. A
#: BrainStem body's board takes them in as they come (0).
INTAKE_LAG = 0.1


class _LetGo:
    """The body as the task's cycle sees it: the board lock is let go while the body works.

    A motion takes as long as the body takes (a cell's drive on a real robot, a query to
    the world in simulation); holding the board through it would keep teammates' entries
    and the token waiting. Only the control thread calls the body, and only inside a
    cycle, where it holds the lock (``node.in_cycle``).
    """

    def __init__(self, body: Body, node: RobotNode) -> None:
        self._body, self._node = body, node

    def _call(self, method: Callable[..., Any], *args: Any) -> Any:
        node = self._node
        if not node.in_cycle:
            return method(*args)
        node.lock.release()
        try:
            return method(*args)
        finally:
            node.lock.acquire()

    def sonar(self, side: str) -> int:
        return self._call(self._body.sonar, side)

    def light(self, side: str) -> int:
        return self._call(self._body.light, side)

    def compass(self) -> float:
        return self._call(self._body.compass)

    def forward(self, anchor: str | None) -> MoveResult:
        return self._call(self._body.forward, anchor)

    def turn(self, direction: int) -> MoveResult:
        return self._call(self._body.turn, direction)

    def stop(self) -> None:
        self._call(self._body.stop)

    def settle(self) -> MoveResult | None:
        """The body's word on a motion it gave up waiting for (see RemoteBody.settle), if it
        can give one."""
        settle = getattr(self._body, "settle", None)
        return None if settle is None else self._call(settle)


@dataclass
class Counters:
    """What a robot did, for its log and the benchmarks."""

    cycles: int = 0
    failures: int = 0  # cycles that failed: a body error, or a bug in the task


class RobotNode:
    """A robot on the team's Zenoh network: task, body and session handed in."""

    def __init__(self, config: RobotConfig, task: Task, options: dict[str, Any], body: Body, spec: BodySpec,
                 session: Any, remote_body: bool = False) -> None:
        self.config, self.task, self.options, self.body, self.spec = config, task, options, body, spec
        self.session = session
        #: The body is a simulated one, behind the world's queries: the control thread
        #: yields to the network (CONTROL_NICE). A body that times its own motions (a
        #: BrainStem's drive pulses) keeps the control thread's priority.
        self.remote_body = remote_body
        self.intake_lag = INTAKE_LAG if remote_body else 0.0
        #: Teammates' entries heard and not yet taken in (see INTAKE_LAG), with when they
        #: came (monotonic). Bounded like an inbox; a flood wakes the network loop.
        self._backlog: deque[tuple[float, Sample]] = deque(maxlen=INBOX_LIMIT)
        self._deferring = False  # entries go to the backlog (once the control thread runs)
        self._cycling = False  # the control thread is running cycles (not finished or faulted)
        self._due = False  # holding the token or near it (Member.due), as of the loop's last look
        #: Whether the robot is not getting ready for its turn now (READY_SHARE; the
        #: control thread waits for this).
        self._unready = threading.Event()
        self._unready.set()
        self.keys = TeamKeys(config.team)
        self.lock = threading.Lock()
        self.counters = Counters()
        self.started = time.monotonic()
        self._stop = threading.Event()
        self.member: Member | None = None
        self.faulted: str | None = None
        #: Whether the control thread is in a cycle, holding the lock (see _LetGo).
        self.in_cycle = False

    # -- bringing a robot up ------------------------------------------------------------------------
    async def run(self, stop: asyncio.Event) -> int:
        """Run until ``stop`` is set; every declaration is undone on every way out."""
        c = self.config
        loop = asyncio.get_running_loop()
        inbox: Inbox[Sample] = Inbox(loop)
        self._inbox = inbox
        control: threading.Thread | None = None
        with TeamLink(self.session, self.keys, self._on_sample, c.robot, provider=self._answer, direct=True) as link:
            self._link = link
            try:
                alive, early = await self._wait_for_peers(inbox)
                own, others = await asyncio.to_thread(self._recover, link)
                start = await asyncio.to_thread(self._where_am_i, own)
                if own:
                    log.info("%s recovered %d own entries; resuming at %s", c.robot, len(own), start)
                setup = RobotSetup(c.robot, list(c.members), start, self.spec, dict(self.options), None, own)
                built = self.task.build(setup, _LetGo(self.body, self), _arbiter(c.arbiter))
                self.board, self.cycle = built.board, built.cycle
                options = ", ".join(f"{k}={v}" for k, v in self.options.items())
                print(f"{c.robot}: task {self.task.name}{f' ({options})' if options else ''}, arbiter "
                      f"{built.cycle.arbiter.name}, {c.body} body {self.spec}, team {c.team} {c.members}",
                      flush=True)
                bb = self.board.blackboard
                bb.merge(others)
                # A fresh team starts its ring at once; a restarted robot joins the running one.
                ring = Ring(c.team, c.robot, c.members, c.hop_timeout, c.loss_timeout, now=time.time(),
                            idle_hold=c.idle_hold, eager=not own, digests=bb.digests, in_flight=IN_FLIGHT,
                            idle_hold_max=c.idle_hold_max)
                with self.lock:
                    self.member = Member(self.keys, c.robot, self.board, ring)
                    for robot in alive:  # heard while waiting: the ring and the board learn it now
                        self.member.heard(self.keys.alive(robot), b"", "alive", time.time())
                control = threading.Thread(target=self._control, args=(link, loop), name=f"{c.robot}-control",
                                           daemon=True)
                control.start()
                self._deferring = self.intake_lag > 0
                await self._serve(link, inbox, stop, early)
                return 0
            finally:
                self._stop.set()
                self._unready.set()
                if control is not None:
                    self._halt(control)
                self._summary()

    def _halt(self, control: threading.Thread) -> None:
        """Stop the control thread without waiting on the body: interrupt what it is doing,
        then stop the drives (the interrupt does both for a body that can be interrupted)."""
        interrupt = getattr(self.body, "interrupt", None)
        if interrupt is not None:
            interrupt()
        control.join(timeout=STOP_WAIT)
        if interrupt is None and not control.is_alive():
            try:
                self.body.stop()
            except BodyError as err:
                log.warning("%s: could not stop the drives: %s", self.config.robot, err)

    def _summary(self) -> None:
        m = self.member
        if m is None:
            return
        # Said where the start was said: a world that sees the process end quotes its last line.
        state = "done" if self.board is not None and self.board.finished else "working"
        print(f"{self.config.robot}: stopped ({state}) after {count(self.counters.cycles, 'cycle')} in "
              f"{time.monotonic() - self.started:.1f} s", flush=True)
        st = m.ring.stats
        log.info("%s: %d cycles in %.1f s, %d turns, %d hops sent, %d skipped, %d tokens issued, %d dropped, "
                 "%d rejected, %d forged, %d samples dropped, %d bytes published, %d bytes of tokens sent",
                 self.config.robot, self.counters.cycles, time.monotonic() - self.started, st.turns, m.stats.hops,
                 st.skipped, st.regenerated, st.dropped, m.intake.rejected, m.stats.forged, self._inbox.dropped,
                 m.stats.published_bytes, m.stats.ring_bytes)

    def _answer(self, selector: str) -> list[tuple[str, bytes]]:
        """The board queryable (on Zenoh's thread): nothing until the robot is up."""
        if self.member is None:
            return []  # still recovering: nothing of ours is worth handing out yet
        with self.lock:
            self._take_in(self._link, whole=True)  # what the team said is part of the answer,
            self.board.publish()  # and what the board derives from it (a map's corrections)
            return self.member.answer(selector)

    def _on_sample(self, sample: Sample) -> None:
        """What Zenoh delivers (on its threads). A teammate's entry waits in the backlog for
        the next control cycle (see INTAKE_LAG) unless the robot's turn is next or now, or
        it runs no cycles; everything else wakes the network loop."""
        if self._deferring and kind_of(sample.key) == "bb":
            backlog = self._backlog
            backlog.append((time.monotonic(), sample))
            if self._due or not self._cycling or len(backlog) > INBOX_LIMIT // 2:
                self._inbox.push(_WAKE)
            return
        self._inbox.push(sample)

    def _take_in(self, link: TeamLink, whole: bool = False) -> None:
        """The backlog into the board, off the network's thread (the lock held): the whole of
        it, or until the robot takes the token (its turn then takes the rest in, with the
        ring). A holder waiting for entries taken in here goes on at the loop's next tick."""
        member, backlog = self.member, self._backlog
        assert member is not None
        said: list[Output] = []
        while backlog and (whole or not member.holding):
            sample = backlog.popleft()[1]
            said += member.heard_entries([(sample.key, sample.payload, sample.kind)])
        self._send(link, said)
        if member.holding:
            self._inbox.push(_WAKE)

    def _backlog_for_loop(self) -> list[tuple[str, bytes, str]]:
        """The backlog's entries for the network loop to take in now (the lock held): all of
        them when the robot's turn is next or now (it needs them), when no cycle will take
        them, or when the oldest has waited :attr:`intake_lag`; otherwise none."""
        backlog = self._backlog
        if not backlog or not (self._due or not self._cycling or time.monotonic() >= self._backlog_due()):
            return []
        out = []
        while backlog:
            sample = backlog.popleft()[1]
            out.append((sample.key, sample.payload, sample.kind))
        return out

    def _backlog_due(self) -> float:
        """When the network loop is to take the backlog in (monotonic; infinity if empty)."""
        backlog = self._backlog
        return backlog[0][0] + self.intake_lag if backlog else float("inf")

    def _recover(self, link: TeamLink) -> tuple[list[Entry], list[Entry]]:
        """Ask the team for everything it holds: our own entries back, and theirs."""
        intake = Intake(self.keys, self.config.members)
        entries = intake.entries(link.fetch(self.keys.board("*"), timeout=1.0), "recovery")
        for why in intake.reasons:
            link.log(f"rejected recovery: {why}", kind="rejected")
        own = [e for e in entries if e.owner == self.config.robot]
        return own, [e for e in entries if e.owner != self.config.robot]

    def _where_am_i(self, own: list[Entry]) -> tuple[int, int, Heading]:
        """Where to start: a simulated body knows its true pose; a real robot restarting
        trusts its last published pose, and starting afresh, its config."""
        true_pose = self._true_pose()
        if true_pose is not None:
            return true_pose
        last = max((e for e in own if e.path == "pose" and not e.deleted), key=lambda e: e.seq, default=None)
        if last is not None and isinstance(last.value, list) and len(last.value) == 3:
            x, y, h = last.value
            return int(x), int(y), Heading(int(h) % 4)
        return self.config.start

    async def _wait_for_peers(self, inbox: Inbox[Sample]) -> tuple[set[str], list[Sample]]:
        """Declarations travel asynchronously: hear the teammates' liveliness before putting,
        so the board's ``team/alive`` starts with everyone who is up. Returns who is alive
        and what else arrived meanwhile (kept for the member)."""
        alive: set[str] = set()
        early: list[Sample] = []
        deadline = time.monotonic() + PEER_WAIT
        others = set(self.config.members) - {self.config.robot}
        while time.monotonic() < deadline and alive != others:
            for s in await inbox.batch(timeout=0.05):
                if s.kind == "alive":
                    robot = s.key.split("/")[2] if s.key.count("/") >= 3 else ""
                    if robot in others and not alive:
                        deadline = min(deadline, time.monotonic() + STRAGGLER_WAIT)
                    if robot in others:
                        alive.add(robot)
                elif s.kind != "gone":
                    early.append(s)
        return alive, early

    # -- the control thread -------------------------------------------------------------------------
    def _control(self, link: TeamLink, loop: asyncio.AbstractEventLoop) -> None:
        """One cycle after another until stopped, done or faulted."""
        if self.remote_body:
            lower_priority(CONTROL_NICE)
        failures = 0
        while not self._stop.is_set():
            try:
                if self.board.finished:
                    # A task may take its word back (a teammate died, the goal moved): then
                    # the robot works again. Until then it still publishes what its board
                    # derives from what the team says (the map's corrections, say).
                    with self.lock:
                        resumed = done_reason(self.task, self.board) is None and self.board.blackboard.take("done", "runtime")
                        news = not resumed and self.board.publish() > 0
                        holding = self.member is not None and self.member.holding
                    if not resumed:
                        self._cycling = False
                        if news and holding:
                            self._inbox.push(_WAKE)
                        self._stop.wait(0.05)
                        continue
                if not self._unready.is_set():
                    self._unready.wait(READY_WAIT)  # the turn needs the interpreter (READY_SHARE)
                    if self._stop.is_set():
                        return
                if failures or self.faulted:
                    self._where_the_body_is()
                begin = getattr(self.body, "begin_cycle", None)
                if begin is not None:
                    begin()  # this cycle's readings, fetched before taking the lock
                with self.lock:
                    self._cycling = True
                    self._take_in(link)
                    self.in_cycle = True
                    try:
                        self.cycle.run(self.board)
                    finally:
                        self.in_cycle = False
                    self.board.publish()
                    reason = done_reason(self.task, self.board)
                    if reason is not None:
                        self.board.blackboard.put("done", reason, "runtime")
                        print(f"{self.config.robot}: done ({reason}) after {count(self.counters.cycles + 1, 'cycle')}",
                              flush=True)
                    holding = self.member is not None and self.member.holding
                self.counters.cycles += 1
                if self.faulted:
                    loop.call_soon_threadsafe(self._rejoin, link)
                failures = 0
            except Exception as err:  # a body failure, or a bug in the task: never a silent end
                if self._stop.is_set() or isinstance(err, BodyInterrupted):
                    return  # interrupted on the way out (the signal stops the body first): not a fault
                kind = "body" if isinstance(err, BodyError) else "task"
                if kind == "task" and failures == 0:  # the traceback once, not every retry
                    log.exception("%s: the task's cycle failed", self.config.robot)
                self.counters.failures += 1
                self._cycling = False
                failures += 1
                if failures <= FAULT_AFTER:
                    log.warning("%s: %s failure %d in a row: %s", self.config.robot, kind, failures, failure(err))
                if failures == FAULT_AFTER:
                    loop.call_soon_threadsafe(self._fault, link, kind, failure(err))
                # Keep trying, slowly once faulted: a body behind a network (a simulated one,
                # across a PAN dropout) or a stem power-cycled may come back.
                self._stop.wait(0.1 if failures < FAULT_AFTER else 0.5)
                continue
            if holding:  # something new to publish: the token may be passed on now
                self._inbox.push(_WAKE)

    def _where_the_body_is(self) -> None:
        """After a failed cycle, before the next: a simulated body says where its world has
        it, and a world started again has put it back at its start. The board takes the
        body's pose (its map is the team's, in the same frame), so the robot does not map
        from where it no longer is, and a motion left unanswered is settled by it. A body
        that cannot say raises as any failing body call does; one without a pose (a
        BrainStem's) is trusted."""
        true_pose = self._true_pose()
        if true_pose is None:
            return
        x, y, heading = true_pose
        with self.lock:
            if true_pose != self.board.pose:
                log.warning("%s: the world has the body at %s, the board at %s (a world started again?): taking "
                            "the body's", self.config.robot, (x, y, heading.name.lower()), self.board.pose)
                self.board.set_pose(x, y, heading, "runtime")

    def _true_pose(self) -> tuple[int, int, Heading] | None:
        """Where the body is, for a simulated one (its world knows); ``None`` for a body that
        cannot say (a BrainStem's)."""
        pose = getattr(self.body, "pose", None)
        return pose() if callable(pose) else None

    def _fault(self, link: TeamLink, kind: str, why: str) -> None:
        """The body is gone (or the task keeps failing): say so on the board and the log,
        publish it, leave the ring.

        The process stays up and keeps answering queries, so nothing it knew is lost; its
        liveliness goes, so teammates skip it at once instead of after a hop timeout.
        """
        self.faulted = why
        with self.lock:
            self.member.ring.leave()  # type: ignore[union-attr]
            e = self.board.blackboard.put("fault", why, "runtime")
            link.put(self.keys.entry(self.config.robot, e.path), encode_entry(e))
        link.log(f"{kind} faulted, leaving the ring: {why}", kind="fault")
        link.leave()

    def _rejoin(self, link: TeamLink) -> None:
        """The body answers again: clear the fault and take our place in the ring back."""
        if not self.faulted:
            return
        link.log(f"the cycle runs again after: {self.faulted}; rejoining the ring", kind="fault")
        self.faulted = None
        with self.lock:
            self.board.blackboard.take("fault", "runtime")
            self.member.ring.join(time.time())  # type: ignore[union-attr]
        link.join()

    # -- the network loop ---------------------------------------------------------------------------
    async def _serve(self, link: TeamLink, inbox: Inbox[Sample], stop: asyncio.Event, early: list[Sample]) -> None:
        member = self.member
        assert member is not None
        pending = early
        async def wake_on_stop() -> None:
            await stop.wait()
            inbox.push(_WAKE)

        stopping = asyncio.ensure_future(wake_on_stop())
        try:
            while not stop.is_set():
                now = time.time()
                with self.lock:
                    wait = min(member.next_deadline(now) - now, 0.5, self._backlog_due() - time.monotonic())
                samples = pending + (await inbox.batch(timeout=max(wait, 0.0)) if wait > 0 else inbox.drain())
                pending = []
                now = time.time()
                ring, rest = ring_first((s for s in samples if s.kind != "wake"), _key)
                for s in ring:  # without the board: a token's "taken" goes out at once
                    self._send(link, member.heard_ring(s.key, s.payload, now))
                with self.lock:
                    self._get_ready(now)
                    entries = self._backlog_for_loop()
                    outputs = member.heard_all(entries + [(s.key, s.payload, s.kind) for s in rest], now)
                    asks = self._send(link, outputs + member.tick(now))
                    self._get_ready(now)
                await self._ask(link, asks)
        finally:
            stopping.cancel()

    def _get_ready(self, now: float) -> None:
        """Whether the turn is near (READY_SHARE): then the backlog is taken in on the
        network loop, and the control thread starts no new cycle."""
        member = self.member
        assert member is not None
        # A quarter of the ring as it goes round now: with teammates gone, a survivor is
        # always near its turn (or holds the token for good), and must not wait for it.
        hops = member.ring.live(now) // READY_SHARE if self.remote_body else 0
        self._due = member.due(now, max(1, hops))
        if hops and self._due:
            self._unready.clear()
        else:
            self._unready.set()

    def _send(self, link: TeamLink, outputs: list[Output]) -> list[Ask]:
        """Put and say what the member says; returns its questions, to be asked without the lock.

        A turn is put on the wire holding the board lock, which keeps the control thread
        out meanwhile: every put lets the interpreter go, and a cycle running then would
        make each one wait for it to come back (a turn's few dozen puts took ten times
        as long).
        """
        asks: list[Ask] = []
        for o in outputs:
            if isinstance(o, Put):
                link.put(o.key, o.payload)
            elif isinstance(o, Say):
                link.log(o.message, logging.INFO if o.routine else logging.WARNING, kind=o.kind)
            else:
                asks.append(o)
        return asks

    async def _ask(self, link: TeamLink, asks: list[Ask]) -> None:
        """Ask the team's queryables (our own among them, so without the lock) and take the replies in."""
        while asks:
            replies: list[tuple[str, bytes]] = []
            for ask in asks:
                replies += await asyncio.to_thread(link.fetch, ask.selector, 0.5)
            with self.lock:
                asks = self._send(link, self.member.fetched(replies, time.time()))  # type: ignore[union-attr]


def _key(sample: Sample) -> str:
    return sample.key


def _follow_parent(robot: str) -> None:
    """A robot started by ``collective sim`` (its pid in :data:`PARENT_ENV`) stops itself,
    with a SIGTERM as a service manager would send, once that process is gone: a SIGKILLed
    sim leaves no robots behind, whatever they were doing (even waiting for their world)."""
    parent = int(os.environ.get(PARENT_ENV, "0") or 0)
    if not parent:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        log.warning("%s: the process that started it (%d) is gone; stopping", robot, parent)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _arbiter(name: str) -> Any:
    from collective.arbiter import ARBITERS

    return ARBITERS[name]()


def run_robot(config: RobotConfig, stopping: Any) -> int:
    """``collective run``: compose the robot (task, session, body) and run until SIGTERM or Ctrl-C.

    ``stopping`` (a graceful :class:`collective.stopping.Stop`) carries the signals, also
    one that comes while the robot is still being composed (opening its session, waiting
    for its world). A signal interrupts the body at once, from the signal handler itself:
    the loop may be waiting for the board lock that a cycle in the middle of a drive
    pulse holds, and stopping must not wait for a body.
    """
    import sys

    from collective.bodies import body_spec, open_body
    from collective.task import resolve_options
    from collective.tasks import load_task
    from collective.transport.link import open_session, reserve_rx_workers

    task = load_task(config.task)
    options = resolve_options(task.options, config.task_options, task.name)
    sys.setswitchinterval(SWITCH_INTERVAL)
    _follow_parent(config.robot)

    async def main(body: Body, spec: BodySpec, session: Any) -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        interrupt = getattr(body, "interrupt", None)

        def on_signal() -> None:
            if interrupt is not None:
                interrupt()
            loop.call_soon_threadsafe(stop.set)

        stopping.on_stop(on_signal)
        node = RobotNode(config, task, options, body, spec, session, remote_body=config.body == "sim")
        return await node.run(stop)

    reserve_rx_workers(len(config.members) - 1)
    with open_session(config.zenoh) as session:
        if held_elsewhere(session, TeamKeys(config.team).alive(config.robot), TWIN_PATIENCE * config.zenoh.lease()):
            # Two processes of one id would take each other's entries for forgeries and
            # republish above them without end, and drive one body.
            raise TransportError(f"robot {config.robot!r} of team {config.team!r} is running already (its liveliness "
                                 f"token is held by another process): stop that one first")
        with open_body(config, session, stopping) as body:
            if stopping.is_set():
                return 0
            return asyncio.run(main(body, body_spec(config, body), session))
