"""Plumbing of a process on a run's network (the world server, robots, viewers): command
line, zenoh session, the run's configuration, the watch on the launcher. Light on purpose: no
pymunk, no numba at import."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from pherocom.agent.errors import Parser
from pherocom.transport.keys import Keys

GIVE_UP_S = 60.0  # a robot or host started by hand: wall seconds without the world before it ends


def set_parent_death_signal(sig: int = signal.SIGTERM) -> None:
    """Linux: have the kernel send ``sig`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort; the watchdog thread covers the rest
        pass


def watch_parent(parent_pid: int | None, on_gone: Callable[[], None], period: float = 0.5) -> None:
    """Call ``on_gone`` (once) when the launcher that started us (``parent_pid``, maybe a grandparent) is gone."""
    if not parent_pid:
        return

    def gone() -> bool:
        if os.getppid() == 1:
            return True
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            pass
        return False

    def run() -> None:
        while not gone():
            time.sleep(period)
        on_gone()

    threading.Thread(target=run, name="parent-watch", daemon=True).start()



def name_process(title: str) -> None:
    """What ``ps``/``top`` show for this process (e.g. ``pherocom robot 17 (run demo-1d60b9)``)
    instead of the fork server's ``python3 -B -c from multiprocessing.forkserver import main ...``.
    Best effort: a title that cannot be set leaves the process as it was."""
    try:
        import setproctitle

        setproctitle.setproctitle(title)
    except Exception:  # noqa: BLE001 - cosmetic; never worth a failed start
        pass


def load_config(path: str | Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"cannot read run config {path}: {e}") from None



def child_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = Parser(prog=prog, description=description)
    p.add_argument("--config", help="run configuration written by the launcher (RUN_DIR/config.json)")
    p.add_argument("--run", help="run id (to fetch the configuration from the launcher instead)")
    p.add_argument("--parent-pid", type=int, default=None, help="exit when this process is gone")
    p.add_argument("--mode", choices=("peer", "client"), default=None)
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--listen", action="append", default=[])
    p.add_argument("--cfg", default=None, help="zenoh JSON5 config file")
    p.add_argument("--auth", default=None, metavar="FILE",
                   help="this process's zenoh credential file (default: its own in the run's auth folder)")
    return p


def credential_file(args, spec, user: str) -> str | None:
    """The zenoh credential file of a child (``--auth``, else ``user``'s in the run's auth
    folder); None for an --insecure run."""
    if getattr(args, "auth", None):
        return args.auth
    d = getattr(spec, "zenoh_auth_dir", None) if spec is not None else None
    if not d:
        return None
    from pherocom.transport.credentials import user_path

    return str(user_path(d, user))


def open_session(mode: str, connect: Sequence[str], listen: Sequence[str] = (), cfg_file: str | None = None,
                 credential=None, patient_ms: int | None = None, secure_client: bool = False):
    """A zenoh session of a member of a run (a child, a host, ctl, a viewer). ``credential`` (a
    transport/credentials.Credential, or the path of its file) authenticates it to the launcher's
    router; ``secure_client``: with a credential it must be a client (a peer would bypass the
    router's access control); ``patient_ms`` lets a client retry its connection that long (a router
    busy shedding a stranger's sockets is waited for, not a crash). Raises ValueError for a bad
    endpoint, config or credential file, zenoh's error when nothing answers."""
    import zenoh

    from pherocom.transport.zconf import patient_client, zenoh_config

    conf = zenoh_config(mode, list(connect), list(listen), cfg_file, False)
    if patient_ms is not None:
        patient_client(conf, patient_ms)
    if credential is not None:
        from pherocom.transport import credentials

        if secure_client and mode == "peer":
            raise ValueError("a secure run's processes are zenoh clients: peers would bypass the router's access control")
        credentials.apply_to_config(conf, credentials.load(credential) if isinstance(credential, str) else credential)
    return zenoh.open(conf)


def session_for(args, connect: Sequence[str] = (), mode: str = "client", auth: str | None = None):
    """A zenoh session for a child: the run's endpoints and child mode (its spec's), unless its
    command line says otherwise; with ``auth`` (a credential file, transport/credentials.py) a
    client authenticated to the launcher's router."""
    from pherocom.transport.zconf import CLIENT_CONNECT_TIMEOUT_MS

    mode = args.mode or mode
    listen = args.listen or (["tcp/127.0.0.1:0"] if mode == "peer" else [])
    patient = mode == "client" and getattr(args, "config", None)  # the launcher's own child: its router is there
    return open_session(mode, args.connect or list(connect), listen, args.cfg, auth or None,
                        CLIENT_CONNECT_TIMEOUT_MS if patient else None, secure_client=True)


def child_session(args, spec, auth: str | None):
    """The session of a world, robot or floor process: with a spec (the launcher's child) the run's
    endpoints and child mode, else (started by hand) only what its command line says."""
    if spec is None:
        return session_for(args, auth=auth)
    return session_for(args, spec.connect, spec.network.child_mode, auth=auth)


def fetch_config(session, run: str, timeout: float = 10.0) -> dict:
    """The run's configuration from the launcher's queryable (for children started by hand)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for reply in session.get(Keys(run).config, timeout=2.0):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        time.sleep(0.2)
    raise ValueError(f"no launcher answered for run {run!r} within {timeout:g} s")


def run_maybe_profiled(fn: Callable[[], None], name: str) -> None:
    """Run ``fn``; with PHEROCOM_PROFILE_DIR set (``bench-swarm --profile``, a debugging aid),
    under cProfile timed by this thread's CPU clock (waits and other processes' load do not
    count), and write the CPU seconds of every thread of this process beside the profile
    (``main`` is the profiled thread; the others are zenoh's, running its callbacks)."""
    prof_dir = os.environ.get("PHEROCOM_PROFILE_DIR")
    if not prof_dir:
        fn()
        return
    import cProfile

    prof = cProfile.Profile(time.thread_time)
    prof.runcall(fn)
    prof.dump_stats(os.path.join(prof_dir, f"{name}.prof"))
    threads, main = {}, None
    for t in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{t}/stat") as f:
                parts = f.read().rsplit(")", 1)
            v = parts[1].split()
            cpu = (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            continue
        if int(t) == threading.main_thread().native_id:
            main = cpu
        else:
            threads[f"{t}:{parts[0].split('(', 1)[1]}"] = cpu
    with open(os.path.join(prof_dir, f"{name}.threads.json"), "w") as f:
        json.dump({"main": main, "threads": threads}, f)


def stop_on_signals(stop: Callable[[], None], parent_pid: int | None) -> None:
    """SIGTERM, SIGINT and the end of the launcher that started us (``parent_pid``) all ``stop`` a
    child: it ends its loop and writes its part of the run."""
    signal.signal(signal.SIGTERM, lambda *_: stop())
    signal.signal(signal.SIGINT, lambda *_: stop())
    watch_parent(parent_pid, stop)


def run_child(session, label: str, body: Callable[[], int]) -> NoReturn:
    """A world, robot or floor process's life on its open session: ``body``'s exit status, or one
    line naming an unexpected error (its traceback in the log) and 1; then the session is closed
    and the process leaves at once."""
    code = 0
    try:
        code = body()
    except Exception as e:  # noqa: BLE001 - one line on stderr, the traceback in the log
        code = report_crash(label, e)
    finally:
        close_and_exit(session, code)


def close_and_exit(session, code: int) -> NoReturn:
    """Close the zenoh session and leave at once: zenoh's threads must not hold up
    interpreter shutdown."""
    try:
        session.close()
    except Exception:  # noqa: BLE001 - leaving anyway
        pass
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def report_crash(label: str, e: BaseException) -> int:
    """A child's unexpected error: the traceback goes to its log (stderr is the
    run's logs/ file), one line names it; returns the exit status."""
    import traceback

    traceback.print_exc()
    print(f"{label}: error: {e}", file=sys.stderr, flush=True)
    return 1


# -- what a process costs (Linux /proc) ---------------------------------------------
_PAGE, _TICK = os.sysconf("SC_PAGE_SIZE"), os.sysconf("SC_CLK_TCK")


def rss_bytes(pid: int | None = None) -> int | None:
    """Resident set size of a process (Linux /proc), None if unknown."""
    try:
        with open(f"/proc/{pid or 'self'}/statm") as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError):
        return None


def uss_bytes(pid: int | None = None) -> int | None:
    """Unique set size (private pages: what the process alone costs), None if unknown."""
    try:
        total = 0
        with open(f"/proc/{pid or 'self'}/smaps_rollup") as f:
            for line in f:
                if line.startswith(("Private_Clean:", "Private_Dirty:")):
                    total += int(line.split()[1]) * 1024
        return total
    except (OSError, ValueError, IndexError):
        return None


def cpu_seconds(pid: int | None = None) -> float | None:
    """User + system CPU seconds of a process (Linux /proc), None if unknown."""
    if pid is None:  # the same utime + stime of every thread, without reading /proc
        t = os.times()
        return t.user + t.system
    try:
        with open(f"/proc/{pid}/stat") as f:
            parts = f.read().rsplit(")", 1)[1].split()
        return (int(parts[11]) + int(parts[12])) / _TICK
    except (OSError, ValueError, IndexError):
        return None
