"""``pherocom swarm --tls`` (transport/tls.py, deploy/zenoh_auth.py): a CA made for the run signs the
router's certificate (its listen addresses in subjectAltName) and one client certificate per zenoh
user; the router listens on tls/ and asks for them (mutual TLS). Unit checks of the certificates,
a real run on loopback, and (slow) a run across two network namespaces whose veth traffic is
captured: over TLS neither the run id nor a key expression crosses in clear, over plain TCP both do."""

from __future__ import annotations

import ipaddress
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pherocom.transport import credentials, tls
from swarm_support import PHEROCOM, Proc, assert_no_process_left, ctl, run_pids, wait_for

READY = re.compile(r"pherocom swarm: ready: run (\S+), .* connect (\S+); out")


# -- (a) the certificates -------------------------------------------------------------------------
def test_the_run_ca_signs_its_members_and_the_router_names_its_addresses():
    from cryptography import x509

    ca = tls.RunCA.create("R-1")
    router = ca.router(tls.listen_names(["tls/10.231.0.1:7447", "tls/[fd00::5]:7447", "tls/box.lan:7447"]))
    cert = x509.load_pem_x509_certificate(router.cert.encode())
    alt = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(alt.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address(a) for a in
                                                             ("10.231.0.1", "fd00::5", "127.0.0.1")}
    assert set(alt.get_values_for_type(x509.DNSName)) == {"box.lan", "localhost"}  # IPs are IPAddress entries only
    assert tls.issued_by(router.cert, ca.cert)
    other = tls.RunCA.create("R-1")  # same run name, another key: not the run's CA
    for user in ("world", "operator", "viewer", "robot-0", "host-1"):
        m = ca.member(user)
        assert tls.common_name(m.cert) == user and m.ca == ca.cert
        assert tls.issued_by(m.cert, ca.cert) and not tls.issued_by(m.cert, other.cert)
        assert not tls.issued_by(other.member(user).cert, ca.cert)
    eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert list(eku) == [x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]
    wild = tls.listen_names(["tls/0.0.0.0:7447"])
    assert {"127.0.0.1", "localhost"} <= set(wild) and set(tls.local_addresses()) <= set(wild)


def test_credential_files_carry_the_tls_field(tmp_path):
    ca = tls.RunCA.create("R-1")
    certs = {u: ca.member(u) for u in ("world", "robot-1")}
    credentials.provision(tmp_path / "auth", ["world", "robot-1", "viewer"], certs)
    c = credentials.load(credentials.user_path(tmp_path / "auth", "robot-1"))
    assert c.tls == certs["robot-1"] and "PRIVATE" not in repr(c)
    assert credentials.load(credentials.user_path(tmp_path / "auth", "viewer")).tls is None  # not given one
    j = credentials.write_join(tmp_path / "auth", 1, "pw", "R-1", ["tls/10.0.0.1:7447"], tls=certs["robot-1"])
    assert credentials.load(j).tls == certs["robot-1"]
    d = json.loads(j.read_text())
    d["tls"] = {"ca": d["tls"]["ca"], "cert": "nope", "key": d["tls"]["key"]}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    bad.chmod(0o600)
    with pytest.raises(credentials.CredentialError, match="tls field is not"):
        credentials.load(bad)


def test_tls_needs_the_secure_mode_and_tcp(tmp_path):
    for args, msg in ((["--tls", "--insecure"], "--tls needs the secure mode (drop --insecure)"),
                      (["--tls", "--listen", "udp/127.0.0.1:7447"], "--tls: the router listens on TLS over TCP"),
                      (["--listen", "tls/127.0.0.1:7447"], "--listen tls/...: give --tls")):
        r = subprocess.run([*PHEROCOM, "swarm", "--robots", "3", "--out", str(tmp_path / "run"), *args],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "run").exists()


def _strip_tls(src: Path, dst: Path) -> Path:
    """A copy of a credential or join file without its certificates (what an old or forged file holds)."""
    d = json.loads(src.read_text())
    d.pop("tls")
    for r in (d.get("robots") or {}).values():
        r.pop("tls", None)
    dst.write_text(json.dumps(d))
    dst.chmod(0o600)
    return dst


def _opens(endpoint: str, cred: credentials.Credential) -> bool:
    import zenoh

    from pherocom.transport.zconf import zenoh_config

    conf = zenoh_config("client", [endpoint], [], None, False)
    credentials.apply_to_config(conf, cred)
    try:
        zenoh.open(conf).close()
        return True
    except Exception:  # noqa: BLE001 - zenoh.ZError "Unable to connect"
        return False


# -- (b) a run on loopback -----------------------------------------------------------------------
@pytest.mark.slow  # 17-20 s of a swarm run (make test-slow; the default run keeps the TLS rules' unit checks above)
def test_three_robots_over_tls_on_loopback(tmp_path):
    """Robots, world, ctl and the viewer bridge all connect over tls/ with their own certificates;
    the same user without its certificates, with another CA's, or on plain tcp/ is refused; no
    file of the run holds a private key but the members' own (the router's and the CA's stay in the
    launcher's memory)."""
    out = tmp_path / "run"
    rrd = tmp_path / "view.rrd"
    sw = Proc([*PHEROCOM, "swarm", "--tls", "--env", "E1", "--robots", "3", "--radius", "6", "--speedup", "40",
               "--duration", "0", "--out", str(out), "--json", "--no-plots", "--quiet", "--viewer", f"rrd:{rrd}"])
    try:
        m = sw.wait_line(READY)
        run, ep = m.group(1), m.group(2)
        assert ep.startswith("tls/127.0.0.1:")
        wait_for(out, lambda st: all(r["steps"] > 30 for r in st["robots"]), "30 steps per robot")  # ctl over TLS
        auth = out / "auth"
        good = credentials.load(auth / "robot-1.json")
        assert _opens(ep, good)
        assert not _opens(ep, credentials.load(_strip_tls(auth / "robot-1.json", tmp_path / "stripped.json")))
        foreign = tls.RunCA.create(run).member("robot-1")
        assert not _opens(ep, credentials.Credential(good.user, good.password, foreign))  # another CA's
        assert not _opens(ep, credentials.Credential(good.user, good.password,
                                                     tls.MemberTls("robot-1", good.tls.ca, foreign.cert, foreign.key)))
        assert not _opens("tcp/" + ep[4:], good)
        r = subprocess.run([*PHEROCOM, "robot", "--auth", str(tmp_path / "stripped.json"), "--connect", ep, "--run", run,
                            "--id", "1"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "cannot open the zenoh session" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        assert ctl(out, "stop").returncode == 0
        rc = sw.finish()
    finally:
        sw.kill()
    assert rc == 0, "".join(sw.stderr)[-2000:]
    s = json.loads("".join(sw.stdout))
    assert s["connect"] == ep and all(p["alive"] and p["steps"] > 30 for p in s["per_robot"])
    assert s["aggregations"] > 0
    assert rrd.stat().st_size > 0  # the viewer bridge fetched the config and logged the run over TLS
    for f in out.rglob("*"):
        if f.is_file():
            keys = f.read_bytes().count(b"BEGIN PRIVATE KEY")
            if f.parent == auth:
                assert keys == 1 and f.stat().st_mode & 0o777 == 0o600, f
                assert tls.common_name(json.loads(f.read_text())["tls"]["cert"]) == f.stem
            else:
                assert keys == 0, f
    assert_no_process_left(run_pids(out))


# -- (c) two hosts: what crosses the veth --------------------------------------------------------
CAPTURE = r"""
import signal, socket, struct, sys
out, port, ifprefix = sys.argv[1], int(sys.argv[2]), sys.argv[3]
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))  # ETH_P_ALL: every frame
s.settimeout(0.2)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
print("capturing", file=sys.stderr, flush=True)
n = 0
with open(out, "wb") as f:
    while not stop:
        try:
            pkt, addr = s.recvfrom(1 << 18)
        except (socket.timeout, InterruptedError):
            continue
        if not addr[0].startswith(ifprefix) or pkt[12:14] != b"\x08\x00":
            continue
        ip = pkt[14:]
        ihl = (ip[0] & 15) * 4
        if ip[9] != 6:
            continue
        tcp = ip[ihl:]
        if port not in struct.unpack("!HH", tcp[:4]):
            continue
        payload = ip[ihl + (tcp[12] >> 4) * 4:struct.unpack("!H", ip[2:4])[0]]
        f.write(payload)
        f.flush()
        n += len(payload)
print(f"captured {n} bytes", file=sys.stderr, flush=True)
"""


def _across(tmp_path: Path, two_hosts, port: int, use_tls: bool) -> tuple[bytes, dict, str]:
    """Launcher, world and 2 robots on host A; robots 2-3 under one `pherocom host` on host B; the TCP
    payloads on A's veth end captured throughout. Returns (captured bytes, summary, run id)."""
    host_a, host_b = two_hosts
    tag = "tls" if use_tls else "tcp"
    out = tmp_path / tag
    cap_file = tmp_path / f"{tag}.bin"
    cap = Proc([*host_a, sys.executable, "-c", CAPTURE, str(cap_file), str(port), "va"])
    sw = hp = None
    try:
        cap.wait_line(re.compile("capturing"), 30)
        sw = Proc([*host_a, *PHEROCOM, "swarm", "--env", "E1", "--robots", "4", "--remote", "2", "--remote-hosts", "1",
                   "--radius", "6", "--speedup", "40", "--out", str(out), "--json", "--no-plots", "--quiet",
                   "--duration", "0", "--listen", f"tcp/10.231.0.1:{port}", *(["--tls"] if use_tls else [])])
        m = sw.wait_line(re.compile(r"`pherocom host --join FILE` with FILE a copy of (\S+/join_host_0\.json)"), 120)
        hostb = tmp_path / f"{tag}-hostB"
        hostb.mkdir()
        join = hostb / "join_host_0.json"
        shutil.copy2(m.group(1), join)
        run = json.loads(join.read_text())["run"]
        if use_tls:
            assert json.loads(join.read_text())["connect"] == [f"tls/10.231.0.1:{port}"]
            # B with the files but not their certificates: refused when it opens its session, one line, exit 2
            for cmd in (["host", "--join", str(_strip_tls(join, hostb / "stripped_host.json")), "--out",
                         str(hostb / "stranger")],
                        ["robot", "--join", str(_strip_tls(out / "auth" / "join_robot_2.json",
                                                           hostb / "stripped_robot.json"))]):
                r = subprocess.run([*host_b, *PHEROCOM, *cmd], capture_output=True, text=True, timeout=60)
                assert r.returncode == 2 and "cannot open the zenoh session" in r.stderr, (cmd, r.stderr)
                assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        hp = Proc([*host_b, *PHEROCOM, "host", "--join", str(join), "--out", str(hostb / "out"), "--json"])
        sw.wait_line(re.compile(r"pherocom swarm: ready:"), 120)
        wait_for(out, lambda st: all(r["steps"] > 30 for r in st["robots"]), "30 steps per robot", prefix=host_a)
        assert ctl(out, "stop", timeout=60, prefix=host_a).returncode == 0
        rc, hrc = sw.finish(120), hp.finish(60)
        os.killpg(cap.p.pid, signal.SIGTERM)
        assert cap.finish(30) == 0, "".join(cap.stderr)
    finally:
        for p in (sw, hp, cap):
            if p is not None:
                p.kill()
    assert rc == 0, "".join(sw.stderr)[-2000:]
    assert hrc == 0, "".join(hp.stderr)[-2000:]
    s = json.loads("".join(sw.stdout))
    per = {p["id"]: p for p in s["per_robot"]}
    assert [per[i]["remote"] for i in range(4)] == [False, False, True, True]
    assert all(p["alive"] and p["steps"] > 30 for p in per.values())
    assert per[2]["aggregations"] + per[3]["aggregations"] > 0  # B's robots heard A's through the router
    assert_no_process_left(run_pids(out))
    return cap_file.read_bytes(), s, run


@pytest.mark.slow
def test_tls_across_two_hosts_hides_the_run_on_the_wire(tmp_path, two_hosts):
    """Over TLS the robots of host B join with their join files and step; their files without the
    certificates are refused; the veth carries none of the run id, key expressions or ViBIT keys
    in clear. The same run on plain TCP does show them (so the check can fail)."""
    wire, s, run = _across(tmp_path, two_hosts, 7447, use_tls=True)
    assert s["connect"].startswith("tls/10.231.0.1:")
    plain, s0, run0 = _across(tmp_path, two_hosts, 7448, use_tls=False)
    assert s0["connect"].startswith("tcp/10.231.0.1:")
    for cap, summary in ((wire, s), (plain, s0)):  # the capture saw the run: every byte host B's robots sent
        sent_b = sum(p["bytes_sent"] for p in summary["per_robot"] if p["remote"])
        assert 0 < sent_b <= len(cap), (len(cap), sent_b)
    for needle in (run0.encode(), b"pherocom/", f"pherocom/{run0}/vibit/".encode()):
        assert needle in plain, needle
    for needle in (run.encode(), b"pherocom/", b"vibit/", b"robot-2"):
        assert needle not in wire, needle
