"""The token ring's state machine, driven through a simulated network and clock."""

from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from collective.ring import (IDLE_HOLD, IDLE_HOLD_MAX, Announce, Fetch, Log, PublishOwn, Ring, RingError, SendToken,
                             Taken, Token, message_from_wire)

HOP = 0.25
LATENCY = 0.001  # one hop on loopback


@dataclass
class Net:
    """N rings on a lossless broadcast medium (every robot watches every ring key)."""

    names: list[str]
    now: float = 0.0
    rings: dict[str, Ring] = field(default_factory=dict)
    dead: set[str] = field(default_factory=set)
    hung: set[str] = field(default_factory=set)
    own_seq: dict[str, int] = field(default_factory=dict)
    published: list[tuple[str, int]] = field(default_factory=list)
    logs: list[str] = field(default_factory=list)
    queue: list[tuple[float, str, object]] = field(default_factory=list)
    writing: bool = True  # robots keep changing their boards

    def __post_init__(self) -> None:
        for n in self.names:
            self.start(n)
        for n in self.names:
            for m in self.names:
                self.rings[n].membership(m, True, self.now, {}, 0)

    def start(self, name: str) -> None:
        self.rings[name] = Ring("t", name, self.names, HOP, now=self.now)
        self.own_seq.setdefault(name, 0)
        for m in self.names:
            if m not in self.dead:
                self.rings[name].membership(m, True, self.now, {}, self.own_seq[name])

    def have(self, name: str) -> dict[str, int]:
        return {m: s for m, s in self.own_seq.items()}

    def apply(self, name: str, effects) -> None:
        for e in effects:
            if isinstance(e, SendToken):
                self.queue.append((self.now + LATENCY, name, e.token))
            elif isinstance(e, Announce):
                self.queue.append((self.now + LATENCY, name, e.taken))
            elif isinstance(e, PublishOwn):
                self.published.append((name, self.own_seq[name]))
            elif isinstance(e, Fetch):
                self.apply(name, self.rings[name].fetched(self.now, self.have(name), self.own_seq[name]))
            elif isinstance(e, Log):
                self.logs.append(f"{name}: {e.message}{' (routine)' if e.routine else ''}")

    def deliver(self) -> None:
        due = [m for m in self.queue if m[0] <= self.now + 1e-9]
        self.queue = [m for m in self.queue if m[0] > self.now + 1e-9]
        assert len(self.queue) < 1000, "message storm"
        for _, sender, message in due:
            if sender in self.dead:
                continue
            for n, ring in self.rings.items():
                if n not in self.dead and n not in self.hung:
                    self.apply(n, ring.receive(message, self.now, self.have(n), self.own_seq[n]))

    def advance(self, seconds: float, step: float = 0.001) -> None:
        for _ in range(int(round(seconds / step))):
            self.now += step
            for n, ring in self.rings.items():
                if n not in self.dead and n not in self.hung:
                    if self.writing and round(self.now / step) % 5 == 0:
                        self.own_seq[n] += 1  # every robot writes its board every 5 ms
                    self.apply(n, ring.tick(self.now, self.have(n), self.own_seq[n]))
            self.deliver()

    def kill(self, name: str) -> None:
        self.dead.add(name)
        for n, ring in self.rings.items():
            if n not in self.dead:
                self.apply(n, ring.membership(name, False, self.now, self.have(n), self.own_seq[n]))
        self.deliver()

    def revive(self, name: str) -> None:
        self.dead.discard(name)
        self.start(name)
        for n, ring in self.rings.items():
            if n != name and n not in self.dead:
                self.apply(n, ring.membership(name, True, self.now, self.have(n), self.own_seq[n]))

    def holders(self) -> list[str]:
        return [n for n, r in self.rings.items() if n not in self.dead and n not in self.hung
                and (r.holding is not None or r.passing is not None)]

    def turns(self) -> dict[str, int]:
        return {n: r.stats.turns for n, r in self.rings.items()}


def kick(net: Net) -> None:
    """Nobody holds a token at first: the loss timeout makes the lowest robot issue one."""
    net.advance(2.0)


def test_the_token_goes_round_and_everyone_publishes_in_turn():
    net = Net(["r1", "r2", "r3"])
    kick(net)
    # A team starting has lost no token: the first one is issued, and said so as such.
    issued = [line for line in net.logs if "issuing" in line]
    assert len(issued) == 1 and issued[0].startswith("r1: no token yet: issuing the first, epoch "), net.logs
    assert issued[0].endswith("(routine)")  # logged as news, not as a warning
    assert not any(line.endswith("(routine)") for line in net.logs if line not in issued)
    assert min(net.turns().values()) > 20
    assert {n for n, _ in net.published} == {"r1", "r2", "r3"}
    assert len(net.holders()) == 1
    hops = net.rings["r1"].stats.hops
    assert hops and max(hops) < HOP


def test_a_quiet_team_slows_its_token_and_the_first_news_brings_the_pace_back():
    net = Net(["r1", "r2", "r3"])
    kick(net)
    busy = sum(net.turns().values())
    net.advance(0.5)
    busy = sum(net.turns().values()) - busy
    net.writing = False  # the team is done: nobody has anything new
    net.advance(2.0)
    assert all(r.hold == IDLE_HOLD_MAX for r in net.rings.values())
    quiet = sum(net.turns().values())
    net.advance(1.0)
    quiet = sum(net.turns().values()) - quiet
    # A turn per IDLE_HOLD_MAX and hop at most, against one per write (5 ms) while busy.
    assert 0 < quiet <= 1 / IDLE_HOLD_MAX + 1 < busy
    assert len(net.holders()) == 1 and not any("issuing" in line for line in net.logs[1:])
    # r2 writes: its turn comes within a slow rotation, and the next holders are quick again.
    net.own_seq["r2"] += 1
    wrote = net.now
    for _ in range(1000):
        if ("r2", net.own_seq["r2"]) in net.published:
            break
        net.advance(0.001)
    assert ("r2", net.own_seq["r2"]) in net.published
    assert net.now - wrote <= 3 * (IDLE_HOLD_MAX + 2 * 0.001)
    net.advance(IDLE_HOLD_MAX + 0.01)
    assert net.rings["r3"].hold == IDLE_HOLD


def test_a_lone_robot_with_nothing_new_takes_its_turns_slower_and_slower():
    ring = Ring("t", "r1", ["r1"], HOP, eager=True)
    now, turns, waits = 0.0, [], []
    ring.tick(now, {}, 0)  # issues the first token to itself
    for _ in range(10):
        deadline = ring.next_deadline(now, 0)
        waits.append(round(deadline - now, 6))
        now = deadline + 1e-9  # a driver sleeps until the deadline, and a little more
        ring.tick(now, {}, 0)
        turns.append(ring.stats.turns)
    assert turns == list(range(1, 11))
    # (the first turn after the token was issued has no rotation before it to be quiet)
    assert waits[:4] == [IDLE_HOLD, IDLE_HOLD, 2 * IDLE_HOLD, 4 * IDLE_HOLD] and waits[-1] == IDLE_HOLD_MAX
    assert ring.next_deadline(now, 1) == now  # something new: its turn at once


def test_a_dead_successor_is_skipped_at_once():
    net = Net(["r1", "r2", "r3"])
    kick(net)
    net.kill("r2")
    before = net.turns()
    net.advance(1.0)
    after = net.turns()
    assert after["r2"] == before["r2"]
    assert after["r1"] > before["r1"] + 10 and after["r3"] > before["r3"] + 10
    assert not any("did not take" in line for line in net.logs)  # liveliness, not a timeout


def test_killing_the_holder_loses_the_token_and_the_lowest_live_robot_issues_a_new_epoch():
    net = Net(["r1", "r2", "r3", "r4"])
    kick(net)
    net.writing = False  # nothing to publish: holders keep the token a while
    for _ in range(500):  # a moment when r1 (the lowest) holds it and r4 knows it took it
        if net.rings["r1"].holding is not None and net.rings["r4"].passing is None:
            break
        net.advance(0.001)
    assert net.rings["r1"].holding is not None
    epoch = net.rings["r2"].newest[0]
    net.kill("r1")
    net.kill("r2")
    net.writing = True
    net.advance(0.05)  # far less than the loss timeout: the holder's death is news enough
    assert net.rings["r3"].newest[0] > epoch
    assert any("r1's liveliness lapsed while it held the token" in line for line in net.logs)
    net.advance(3.0)
    assert net.rings["r3"].stats.turns > 10 and net.rings["r4"].stats.turns > 10
    assert len(net.holders()) == 1


def test_a_successor_dying_while_taking_the_token_is_skipped_without_waiting():
    net = Net(["r1", "r2", "r3"])
    kick(net)
    for _ in range(500):
        if net.rings["r1"].passing is not None and net.rings["r1"].passing[0].holder == "r2":
            break
        net.advance(0.001)
    epoch = net.rings["r1"].newest[0]
    regenerated = net.rings["r1"].stats.regenerated + net.rings["r3"].stats.regenerated
    net.kill("r2")
    assert any("skipping r2: its liveliness lapsed" in line for line in net.logs)
    net.advance(1.0)
    assert net.rings["r3"].newest[0] == epoch  # the same token went on: no loss, no new epoch
    assert net.rings["r1"].stats.regenerated + net.rings["r3"].stats.regenerated == regenerated


def test_a_hung_robot_is_skipped_after_the_hop_timeout_and_readmitted_when_it_answers():
    net = Net(["r1", "r2", "r3"])
    kick(net)
    net.hung.add("r2")  # alive by liveliness, silent on the ring
    net.advance(3.0)
    assert any("skipping r2: it did not take the token" in line for line in net.logs)
    assert net.turns()["r1"] > 10 and net.turns()["r3"] > 10
    net.hung.discard("r2")
    net.rings["r2"] = Ring("t", "r2", net.names, HOP, now=net.now)  # woke with stale state gone
    for m in net.names:
        net.rings["r2"].membership(m, True, net.now, {}, net.own_seq["r2"])
    before = net.turns()["r2"]
    net.advance(3.0)
    assert net.turns()["r2"] > before
    assert len(net.holders()) == 1


def test_a_restarted_robot_rejoins_at_its_place():
    net = Net(["r1", "r2", "r3"])
    kick(net)
    net.kill("r3")
    net.advance(1.0)
    net.revive("r3")
    net.advance(2.0)
    assert net.rings["r3"].stats.turns > 5
    assert len(net.holders()) == 1


def test_old_epoch_tokens_and_other_teams_are_dropped():
    ring = Ring("t", "r1", ["r1", "r2"], HOP)
    ring.membership("r2", True, 0.0, {}, 0)
    ring.receive(Token("t", 5, 3, "r2", ("r1", "r2"), {}), 0.1, {}, 0)
    effects = ring.receive(Token("t", 4, 99, "r1", ("r1", "r2"), {}), 0.2, {}, 0)
    assert ring.holding is None and any("old epoch 4" in e.message for e in effects if isinstance(e, Log))
    effects = ring.receive(Token("u", 9, 1, "r1", ("r1", "r2"), {}), 0.3, {}, 0)
    assert ring.holding is None and ring.stats.dropped == 1 and isinstance(effects[0], Log)


def test_holding_a_token_fetches_what_the_vector_says_is_missing_before_publishing():
    ring = Ring("t", "r2", ["r1", "r2"], HOP)
    ring.membership("r1", True, 0.0, {}, 0)
    effects = ring.receive(Token("t", 1, 1, "r2", ("r1", "r2"), {"r1": 10}), 0.0, {"r1": 7}, 3)
    assert isinstance(effects[0], Announce) and effects[1] == Fetch({"r1": 7})
    effects = ring.fetched(0.01, {"r1": 10}, 3)
    assert effects[0] == PublishOwn(0)
    sent = effects[1].token
    assert sent.holder == "r1" and sent.vv == {"r1": 10, "r2": 3} and sent.seq == 2


def test_ring_messages_round_trip_and_garbage_is_rejected():
    token = Token("t", 2, 7, "r1", ("r1", "r2"), {"r1": 4}, {"r2": 99}, "r2")
    assert message_from_wire(token.to_wire()) == token
    taken = Taken("t", 2, 7, "r1")
    assert message_from_wire(taken.to_wire()) == taken
    for bad in ([], {"kind": "token"}, token.to_wire() | {"epoch": -1}, token.to_wire() | {"holder": "r9"},
                token.to_wire() | {"order": ["r1", "r1"]}, token.to_wire() | {"vv": {"r1": "x"}},
                {"kind": "hello", "team": "t", "epoch": 1, "seq": 1}, token.to_wire() | {"seq": 2 ** 70}):
        with pytest.raises(RingError):
            message_from_wire(bad)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(["kill", "revive", "hang", "wake", "wait"]),
                          st.sampled_from(["r1", "r2", "r3", "r4"])), min_size=1, max_size=8))
def test_after_any_faults_one_token_circulates_among_the_living(schedule):
    net = Net(["r1", "r2", "r3", "r4"])
    kick(net)
    for action, robot in schedule:
        if action == "kill" and robot not in net.dead:
            net.kill(robot)
        elif action == "revive" and robot in net.dead:
            net.revive(robot)
        elif action == "hang":
            net.hung.add(robot)
        elif action == "wake" and robot in net.hung:
            net.hung.discard(robot)
        net.advance(0.3)
    net.hung.clear()
    for name in net.names:  # anyone still alive wakes up; the dead stay dead
        if name in net.dead:
            continue
    net.advance(6.0)
    living = [n for n in net.names if n not in net.dead]
    if not living:
        return
    before = net.turns()
    net.advance(3.0)
    after = net.turns()
    assert len(net.holders()) == 1, (schedule, net.holders())
    assert all(after[n] > before[n] for n in living), (schedule, before, after)


def test_a_gap_under_the_newest_seq_is_found_by_the_digest_and_fetched_whole():
    ours = {"r1": 111}
    ring = Ring("t", "r2", ["r1", "r2"], HOP, digests=lambda: dict(ours))
    ring.membership("r1", True, 0.0, {}, 0)
    # We hold r1's newest seq (10) but not the same set of versions as r1 does.
    effects = ring.receive(Token("t", 1, 1, "r2", ("r1", "r2"), {"r1": 10}, {"r1": 222}), 0.0, {"r1": 10}, 3)
    assert Fetch({"r1": 0}) in effects
    ours["r1"] = 222
    ring2 = Ring("t", "r2", ["r1", "r2"], HOP, digests=lambda: {"r1": 222, "r2": 7})
    ring2.membership("r1", True, 0.0, {}, 0)
    effects = ring2.receive(Token("t", 1, 1, "r2", ("r1", "r2"), {"r1": 10}, {"r1": 222}), 0.0, {"r1": 10}, 3)
    assert not any(isinstance(e, Fetch) for e in effects)
    sent = next(e.token for e in effects if isinstance(e, SendToken))
    assert sent.dg == {"r1": 222, "r2": 7}


def test_a_holder_waits_for_entries_in_flight_and_fetches_only_those_that_never_come():
    ring = Ring("t", "r2", ["r1", "r2", "r3"], HOP, in_flight=0.05)
    for r in ("r1", "r3"):
        ring.membership(r, True, 0.0, {}, 0)
    token = Token("t", 1, 1, "r2", ("r1", "r2", "r3"), {"r1": 10, "r3": 4})
    effects = ring.receive(token, 0.0, {"r1": 7, "r3": 4}, 3)
    assert effects == [Announce(Taken("t", 1, 1, "r2"))]  # said at once; no query yet
    assert ring.next_deadline(0.0, 3) == 0.05
    assert ring.arrived(0.01, {"r1": 9, "r3": 4}, 3) == []  # some of r1's, not all
    effects = ring.arrived(0.02, {"r1": 10, "r3": 4}, 3)  # the rest: the turn goes on
    assert effects[0] == PublishOwn(0) and effects[1].token.holder == "r3"
    # Next time r1's entries are lost: after the wait, only they are asked for.
    token = Token("t", 1, 5, "r2", ("r1", "r2", "r3"), {"r1": 12, "r2": 3, "r3": 4})
    ring.receive(token, 1.0, {"r1": 10, "r3": 4}, 5)
    assert ring.tick(1.04, {"r1": 10, "r3": 4}, 5) == []
    assert ring.tick(1.05, {"r1": 10, "r3": 4}, 5) == [Fetch({"r1": 10})]
    effects = ring.fetched(1.06, {"r1": 12, "r3": 4}, 5)
    assert effects[0] == PublishOwn(3) and effects[1].token.vv["r1"] == 12


def test_a_token_taken_without_the_board_is_announced_at_once_and_decided_with_it():
    ring = Ring("t", "r2", ["r1", "r2"], HOP, in_flight=0.05)
    ring.membership("r1", True, 0.0, {}, 0)
    effects = ring.receive(Token("t", 1, 1, "r2", ("r1", "r2"), {"r1": 10}), 0.0, None, None)
    assert effects == [Announce(Taken("t", 1, 1, "r2"))] and ring.holding is not None
    effects = ring.tick(0.001, {"r1": 10}, 3)  # nothing missing after all: on with the turn
    assert effects[0] == PublishOwn(0) and effects[1].token.holder == "r1"


def test_a_robot_is_due_while_it_holds_the_token_or_is_next_to_take_it():
    net = Net(["r1", "r2", "r3", "r4"])
    kick(net)
    seen, nexts, seconds = 0, 0, 0
    for _ in range(200):
        net.advance(0.001)
        holder = next((n for n, r in net.rings.items() if r.holding is not None), None)
        if holder is None:
            continue
        following = net.names[(net.names.index(holder) + 1) % 4]
        after = net.names[(net.names.index(holder) + 2) % 4]
        due = {n for n, r in net.rings.items() if r.due(net.now)}
        # the holder, and whoever has heard the token handed to its predecessor: never more
        assert holder in due and due <= {holder, following}, (holder, due)
        # within two hops: the one after that too, once it has heard
        within2 = {n for n, r in net.rings.items() if r.due(net.now, within=2)}
        assert due <= within2 <= {holder, following, after}, (holder, within2)
        seen += 1
        nexts += following in due
        seconds += after in within2
    assert seen > 20 and nexts > 0 and seconds > 0


def test_a_dead_robot_is_no_hop_between_a_robot_and_its_turn():
    net = Net(["r1", "r2", "r3", "r4"])
    kick(net)
    r1 = net.rings["r1"]
    heard = {}
    for _ in range(30):
        net.advance(0.001)
        heard.setdefault(("alive", r1.newest[2]), (r1.due(net.now), r1.due(net.now, within=2)))
    net.kill("r3")
    net.advance(0.05)
    for _ in range(30):
        net.advance(0.001)
        heard.setdefault(("r3 dead", r1.newest[2]), (r1.due(net.now), r1.due(net.now, within=2)))
    # (due, due within two) for r1 as it hears who took the token
    assert heard[("alive", "r3")] == (False, True) and heard[("alive", "r2")] == (False, False)
    assert heard[("r3 dead", "r4")] == (True, True) and heard[("r3 dead", "r2")] == (False, True)


def test_a_robot_that_left_the_ring_issues_no_token_over_a_lone_teammates_turns():
    # r1's body faulted: it left the ring (its liveliness went) while its process runs on
    # and hears the ring. r2, alone, holds the token and passes nothing on: that silence
    # must not make r1 issue a token, which, newer, would void r2's turn after turn.
    net = Net(["r1", "r2"])
    kick(net)
    r1, r2 = net.rings["r1"], net.rings["r2"]
    net.writing = False  # nothing to publish: holders keep the token a while
    for _ in range(500):  # a moment when r2 holds the token and r1 knows it took it
        if r2.holding is not None and r1.passing is None and r1.holding is None:
            break
        net.advance(0.001)
    assert r2.holding is not None
    net.writing = True
    r1.leave()
    net.apply("r2", r2.membership("r1", False, net.now, net.have("r2"), net.own_seq["r2"]))
    net.advance(0.5)
    issued, epoch, turns = r1.stats.regenerated, r2.newest[0], r2.stats.turns
    net.advance(5.0)
    assert r1.stats.regenerated == issued and r2.newest[0] == epoch and r2.holding is not None
    assert r2.stats.turns > turns + 500  # a turn every write (5 ms), none lost
    # back: its teammate hears it alive again and hands it the token
    r1.join(net.now)
    net.apply("r2", r2.membership("r1", True, net.now, net.have("r2"), net.own_seq["r2"]))
    before = r1.stats.turns
    net.advance(1.0)
    assert r1.stats.turns > before + 10 and len(net.holders()) == 1
    # away with no token, it has nothing to wake for: a driver sleeps until news comes
    away = Ring("t", "r1", ["r1", "r2"], HOP, eager=True)
    away.leave()
    assert away.next_deadline(0.0, 0) == float("inf") and away.tick(100.0, {}, 0) == []
