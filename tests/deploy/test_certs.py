"""`collective certs`: the team CA, robot certificates and their zenoh configs."""

import argparse
import stat

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from collective.certs import SERVICES, CertError, make_team_certs, parse_robots, register, team_acl, zenoh_config


def test_a_team_ca_signs_one_certificate_per_robot_and_service(tmp_path):
    made = make_team_certs("t", "r1,r2,r3", tmp_path / "out")
    ca = x509.load_pem_x509_certificate(made.ca_cert.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert set(made.identities) == {"r1", "r2", "r3", *SERVICES}
    for name, files in made.identities.items():
        cert = x509.load_pem_x509_certificate(files.cert.read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.SERVER_AUTH in eku and ExtendedKeyUsageOID.CLIENT_AUTH in eku
        assert stat.S_IMODE(files.key.stat().st_mode) == 0o600
        assert files.ca.read_bytes() == made.ca_cert.read_bytes()
        zenoh.Config.from_file(str(files.config))  # zenoh itself accepts every key
    assert stat.S_IMODE(made.ca_key.stat().st_mode) == 0o600
    text = made["r2"].config.read_text()
    assert text.startswith("//") and str(made["r2"].key) in text and '"enable_mtls": true' in text


def test_the_acl_lets_each_robot_write_only_its_own_keys():
    acl = team_acl("t", ["r1", "r2"])
    rules = {r["id"]: r for r in acl["rules"]}
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert rules["own-r2"]["key_exprs"] == ["collective/t/r2/**"] and "put" in rules["own-r2"]["messages"]
    assert rules["own-body-r2"]["key_exprs"] == ["collective/t/r2/body/**"]
    policies = {p["id"]: p for p in acl["policies"]}
    # No rule a robot has lets it put beyond its own keys: tokens travel on the sender's own key.
    robot_rules = [rules[i] for p in acl["policies"] if "cn-r2" in p["subjects"] for i in p["rules"]]
    assert all(k.startswith("collective/t/r2/") for r in robot_rules if "put" in r["messages"]
               and r["flows"] == ["ingress"] for k in r["key_exprs"])
    assert policies["robot-r2"]["subjects"] == ["cn-r2"] and "cn-monitor" not in policies["robots"]["subjects"]
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects["cn-r1"] == ["r1"] and subjects["cn-world"] == ["world"]


@pytest.mark.parametrize("team, robots, kwargs, says", [
    ("t", "", {}, "no robots"),
    ("t", "r1,,r2", {}, "empty robot id"),
    ("t", "r1,R2", {}, "'R2' must be"),
    ("t", "r1,r1", {}, "repeat: r1"),
    ("t", "r1,world", {}, "taken by a team service"),
    ("Team!", "r1", {}, "team name"),
    ("t", "r1", {"listen": ["tcp/0.0.0.0:7447"]}, "must be a TLS endpoint"),
    ("t", "r1", {"mode": "client"}, "needs somewhere to connect"),
    ("t", "r1", {"days": 0}, "days must be"),
    ("t", "r1", {"listen": ["tls/127.0.0.1:99999"]}, "needs a port, .* 0 to 65535"),
    ("t", "r1", {"connect": ["tls/:0"]}, "needs a port, .* 1 to 65535"),
    ("t", "r1", {"deploy_dir": "etc/tls"}, "must be an absolute path"),
    ("t", "r1", {"lease_ms": 0}, "--lease-ms must be above 0, got 0"),
])
def test_bad_input_is_a_clear_error(tmp_path, team, robots, kwargs, says):
    with pytest.raises(CertError, match=says):
        make_team_certs(team, robots, tmp_path / "out", **kwargs)
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_an_existing_team_is_not_overwritten_without_force(tmp_path):
    first = make_team_certs("t", "r1", tmp_path).ca_cert.read_bytes()
    with pytest.raises(CertError, match="not empty"):
        make_team_certs("t", "r1", tmp_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(CertError, match="not a directory"):
        make_team_certs("t", "r1", tmp_path / "file")
    again = make_team_certs("t", "r1,r2", tmp_path, force=True)
    assert again.ca_cert.read_bytes() != first and again["r2"].cert.exists()


def test_configs_name_the_files_where_they_will_be_deployed(tmp_path):
    made = make_team_certs("t", "r1", tmp_path / "o", deploy_dir="/etc/collective/tls", mode="client",
                           connect=["tls/10.0.0.1:7447"])
    text = made["r1"].config.read_text()
    assert "/etc/collective/tls/key.pem" in text and str(tmp_path) not in text
    assert '"mode": "client"' in text
    assert '"mode": "router"' in made["router"].config.read_text()
    cfg = zenoh_config({"ca": "a", "cert": "b", "key": "c"}, "t", ["r1"], overrides={"transport": {"link": {"tx": {"lease": 3000}}}})
    assert cfg["transport"]["link"]["tx"] == {"lease": 3000, "keep_alive": 4} and cfg["transport"]["link"]["protocols"] == ["tls"]


def _command(argv):
    parser = argparse.ArgumentParser(prog="collective")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_the_certs_command(tmp_path, capsys):
    assert _command(["certs", "--team", "t", "--robots", "r1,r2", "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "keep it off the robots" in out and "r2:" in out and (tmp_path / "c" / "r2" / "zenoh.json5").is_file()
    assert _command(["certs", "--team", "t", "--robots", "r1,r2", "--out", str(tmp_path / "c")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert _command(["certs", "--team", "t", "--robots", "r1,r2", "--out", str(tmp_path / "c"), "--force"]) == 0
    assert _command(["certs", "--team", "t", "--robots", "x y", "--out", str(tmp_path / "d")]) == 2
    assert "collective: error: robot id 'x y'" in capsys.readouterr().err


def test_robot_lists():
    assert parse_robots(" r1, r2 ,r3") == ["r1", "r2", "r3"] and parse_robots(["a"]) == ["a"]
