"""Suite-wide set-up, and the two_hosts fixture (network namespaces) of the multi-host tests."""

import os
import shutil
import signal
import subprocess
import uuid

import pytest

# Tests stop their children with SIGINT, as a terminal's Ctrl-C would. A test run started in the
# background of a non-interactive shell (a CI runner, `make test &`) inherits SIGINT *ignored*, and
# every child would inherit that too and never see the signal: exec resets a handled signal to the
# default, but keeps an ignored one. Handling it here gives the children the default disposition.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


# -- two hosts: network namespaces joined by a veth pair -------------------------------------------
def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)


@pytest.fixture
def two_hosts():
    """Network namespaces A (10.231.0.1) and B (10.231.0.2) joined by a veth pair, loopback up in each."""
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("needs root and iproute2 to make network namespaces")
    tag = uuid.uuid4().hex[:6]
    a, b = f"pca{tag}", f"pcb{tag}"
    va, vb = f"va{tag}", f"vb{tag}"
    made: list[str] = []
    try:
        for ns in (a, b):
            r = _ip("netns", "add", ns)
            if r.returncode != 0:
                pytest.skip(f"cannot make a network namespace here: {r.stderr.strip()}")
            made.append(ns)
        steps = [("link", "add", va, "type", "veth", "peer", "name", vb), ("link", "set", va, "netns", a),
                 ("link", "set", vb, "netns", b), ("-n", a, "addr", "add", "10.231.0.1/24", "dev", va),
                 ("-n", b, "addr", "add", "10.231.0.2/24", "dev", vb), ("-n", a, "link", "set", va, "up"),
                 ("-n", b, "link", "set", vb, "up"), ("-n", a, "link", "set", "lo", "up"),
                 ("-n", b, "link", "set", "lo", "up")]
        for st in steps:
            r = _ip(*st)
            if r.returncode != 0:
                pytest.skip(f"cannot wire the namespaces: ip {' '.join(st)}: {r.stderr.strip()}")
        yield ("ip", "netns", "exec", a), ("ip", "netns", "exec", b)
    finally:
        for ns in made:
            _ip("netns", "del", ns)  # the veth pair goes with its namespaces


# -- a Dask scheduler and two workers on loopback (tests/dask_support.py) ---------------------------
@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    """One cluster for every test of --scheduler (sweep, tune): its start and stop cost seconds."""
    from dask_support import Cluster

    c = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        yield c
    finally:
        c.close()
