"""TLS with mutual authentication and the team's access control, with real sessions on loopback."""

import time

import pytest
import zenoh

from collective.certs import make_team_certs, write_zenoh_config, zenoh_config
from collective.sim.zenoh_team import free_endpoint
from deploy_harness import World, spawn_robot, stop, write_robot_toml

T = "collective/t"


def tls_endpoint() -> str:
    return free_endpoint().replace("tcp/", "tls/")


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    return make_team_certs("t", "r1,r2", tmp_path_factory.mktemp("certs") / "team")


def open_as(certs, tmp_path, name, listen=(), connect=()):
    path = write_zenoh_config(tmp_path / f"{name}-{time.monotonic_ns()}.json5",
                              zenoh_config(certs[name], "t", ["r1", "r2"], listen=listen, connect=connect), name)
    return zenoh.open(zenoh.Config.from_file(str(path)))


def until(look, timeout=10.0, every=0.1):
    """``look()`` once it gives something true, asking again (bounded) while it does not:
    declarations travel asynchronously, and slower on a loaded machine."""
    deadline = time.monotonic() + timeout
    got = look()
    while not got and time.monotonic() < deadline:
        time.sleep(every)
        got = look()
    return got


def wait_for_peer(session, n=1, timeout=10.0):
    return until(lambda: len(list(session.info.peers_zid())) >= n, timeout, every=0.05)


def subscribed(sender, key, heard):
    """Whether a put of ``sender`` on ``key`` (its own) reaches the list ``heard`` fills,
    putting again (bounded) until it does."""
    return until(lambda: sender.put(key, b"probe") or key in heard)


def settle(heard, expected, timeout=5.0):
    """Wait (bounded) until ``expected`` has been heard; then a little more for stragglers."""
    until(lambda: expected <= set(heard), timeout, every=0.02)
    time.sleep(0.3)


def test_a_robot_may_write_only_its_own_keys(certs, tmp_path):
    where = tls_endpoint()
    r1 = open_as(certs, tmp_path, "r1", listen=[where])
    r2 = open_as(certs, tmp_path, "r2", connect=[where])
    try:
        assert wait_for_peer(r1) and wait_for_peer(r2)
        at_r1, at_r2 = [], []
        r1.declare_subscriber(f"{T}/**", lambda s: at_r1.append(str(s.key_expr)))
        r2.declare_subscriber(f"{T}/**", lambda s: at_r2.append(str(s.key_expr)))
        # Declarations travel asynchronously: probe on keys of their own until both hear.
        assert subscribed(r2, f"{T}/r2/probe", at_r1) and subscribed(r1, f"{T}/r1/probe", at_r2)
        r2.put(f"{T}/r1/bb/pose", b"forged by r2")       # r1's board: refused
        r2.delete(f"{T}/r1/bb/map/0/0")                    # so is deleting it
        r2.put(f"{T}/r1/log", b"forged log")               # and r1's log
        r2.put(f"{T}/r2/bb/pose", b"r2's own")            # its own: through
        r2.put(f"{T}/r1/ring", b"a token forged for r1")   # r1's ring key: refused too
        r2.put(f"{T}/r2/ring", b"r2's token")              # tokens travel on the sender's own key
        r1.put(f"{T}/r2/bb/pose", b"forged by r1")       # the other way round, on the connecting side
        r1.put(f"{T}/r1/bb/pose", b"r1's own")
        settle(at_r1 + at_r2, {f"{T}/r2/bb/pose", f"{T}/r2/ring"})
        assert f"{T}/r2/bb/pose" in at_r1 and f"{T}/r2/ring" in at_r1 and f"{T}/r1/ring" not in at_r1
        remote_at_r1 = [k for k in at_r1 if k in (f"{T}/r1/bb/pose", f"{T}/r1/bb/map/0/0", f"{T}/r1/log")]
        assert remote_at_r1 == [f"{T}/r1/bb/pose"]  # only r1's own put, delivered locally
        assert f"{T}/r1/bb/pose" in at_r2 and at_r2.count(f"{T}/r2/bb/pose") == 1  # r2's own, locally

        # Liveliness, queryables and replies follow the same rules.
        tokens = [r2.liveliness().declare_token(f"{T}/r2/alive"),
                  r2.liveliness().declare_token(f"{T}/r1/alive")]  # r2 pretending r1 is alive: refused
        keep = [tokens, r2.declare_queryable(f"{T}/*/bb/**", lambda q: (q.reply(f"{T}/r1/bb/pose", b"r2's copy of r1's pose"),
                                                       q.reply(f"{T}/r2/bb/pose", b"r2's own"))),
                r2.declare_queryable(f"{T}/r1/body/**", lambda q: q.reply(f"{T}/r1/body/sense", b"fake sonar"))]
        assert until(lambda: [r for r in r1.liveliness().get(f"{T}/r2/alive", timeout=1) if r.ok])
        assert until(lambda: [r for r in r1.get(f"{T}/*/bb/**", timeout=1) if r.ok and "r2/bb" in str(r.ok.key_expr)])
        alive = [str(r.ok.key_expr) for r in r1.liveliness().get(f"{T}/*/alive", timeout=2) if r.ok]
        boards = sorted(str(r.ok.key_expr) for r in r1.get(f"{T}/*/bb/**", timeout=2) if r.ok)
        body = [r for r in r1.get(f"{T}/r1/body/sense", timeout=1)]
        assert alive == [f"{T}/r2/alive"]
        assert boards == [f"{T}/r1/bb/pose", f"{T}/r2/bb/pose"]  # teammates answer with copies
        assert body == [] and keep  # nobody but the world may serve r1's body
    finally:
        r2.close()
        r1.close()


def test_the_world_serves_each_robot_its_own_body_only(certs, tmp_path):
    where = tls_endpoint()
    world = open_as(certs, tmp_path, "world", listen=[where])
    r2 = open_as(certs, tmp_path, "r2", connect=[where])
    try:
        assert wait_for_peer(r2)
        asked = []
        served = world.declare_queryable(f"{T}/*/body/**", lambda q: (asked.append(str(q.selector.key_expr)),
                                                            q.reply(str(q.selector.key_expr), b"readings")))
        own = until(lambda: [r.ok.payload.to_bytes() for r in r2.get(f"{T}/r2/body/sense", timeout=1) if r.ok])
        other = list(r2.get(f"{T}/r1/body/forward", timeout=1))  # driving r1's body: refused
        assert own == [b"readings"] and other == [] and set(asked) == {f"{T}/r2/body/sense"} and served
    finally:
        r2.close()
        world.close()


def test_no_team_certificate_no_link(certs, tmp_path):
    where = tls_endpoint()
    r1 = open_as(certs, tmp_path, "r1", listen=[where])
    stranger = make_team_certs("t", "r1,r2,intruder", tmp_path / "other")  # another CA, same names
    heard = []
    r1.declare_subscriber(f"{T}/**", lambda s: heard.append(str(s.key_expr)))
    tries = {}
    plain = zenoh.Config()
    plain.insert_json5("connect/endpoints", f'["{where.replace("tls/", "tcp/")}"]')
    tries["plain tcp"] = plain
    no_cert = zenoh.Config()
    no_cert.insert_json5("connect/endpoints", f'["{where}"]')
    no_cert.insert_json5("transport/link/tls/root_ca_certificate", f'"{certs.ca_cert}"')
    no_cert.insert_json5("transport/link/tls/verify_name_on_connect", "false")
    tries["tls, no client certificate"] = no_cert
    path = write_zenoh_config(tmp_path / "x.json5", zenoh_config(stranger["r2"], "t", ["r1", "r2"], connect=[where]), "x")
    tries["another CA's r2"] = zenoh.Config.from_file(str(path))
    try:
        for what, config in tries.items():
            config.insert_json5("scouting/multicast/enabled", "false")
            s = zenoh.open(config)
            try:
                time.sleep(1.0)
                s.put(f"{T}/r2/bb/pose", what.encode())
                time.sleep(0.3)
                assert list(s.info.peers_zid()) == [], what
            finally:
                s.close()
        assert list(r1.info.peers_zid()) == [] and heard == []
    finally:
        r1.close()


def test_a_tls_team_maps_the_office(certs, tmp_path):
    where = tls_endpoint()
    names = ["r1", "r2"]
    wcfg = write_zenoh_config(tmp_path / "world.json5", zenoh_config(certs["world"], "t", names, listen=[where]), "w")
    procs = []
    with World(zenoh.Config.from_file(str(wcfg)), "t", 2) as world:
        try:
            for n in names:
                zc = write_zenoh_config(tmp_path / f"{n}.json5", zenoh_config(
                    certs[n], "t", names, listen=["tls/127.0.0.1:0"], connect=[where]), n)
                procs.append(spawn_robot(write_robot_toml(tmp_path / f"{n}.toml", n, "t", names, zc),
                                         tmp_path / f"{n}.log"))
            logs = lambda: "".join((tmp_path / f"{n}.log").read_text() for n in names)  # noqa: E731
            assert world.wait(world.all_done, 60, procs), logs()
            held = world.boards_agree(names)
            coverage, accuracy = world.score()
        finally:
            stop(procs)
    assert held["r1"] == held["r2"] and coverage >= 0.99 and accuracy >= 0.99, (coverage, accuracy)
    assert min(world.ring.taken.values()) >= 3 and world.rejected == 0
    assert "rejected" not in logs()
