"""The end of a launcher's run (deploy/swarm.Launcher.shutdown): what held when it ended (every
robot's process alive, its liveliness token held, the world alive, the resources used), then every
process stopped (the run's stop command, reaping: deploy/supervisor.Processes), the viewer bridge
stopped, the results written (deploy/swarm_results.py, world/rundir.py), the run's secrets removed,
the pictures drawn and the zenoh session closed."""

from __future__ import annotations

import time
from dataclasses import dataclass

from pherocom.transport.protocol import CmdStop
from pherocom.world import rundir

from . import zenoh_auth
from .swarm_results import RunEnd, robot_ends, write_results


@dataclass(frozen=True)
class AtEnd:
    """What held when the run's end began, before any process was stopped."""

    t_end: float  # time.monotonic()
    alive: dict[int, bool]  # robot id -> its current process alive
    present: dict[int, bool]  # robot id -> its process held its liveliness token
    world_alive: bool
    resources: dict  # deploy/swarm_resources.ResourceMeter.measure


def end_run(la) -> dict | None:
    """Stop everything of launcher ``la`` (deploy/swarm.Launcher) and write the results; None when
    nothing ever started (no session, no child)."""
    if not la.bus.opened and not la.history:
        la.procs.end()
        return None
    t_end = time.monotonic()
    la.liveness.end(la.children)
    at = AtEnd(t_end, {rid: c.alive() for rid, c in la.children.items()},
               {rid: la.presence.present(rid) for rid in la.children}, bool(la.world and la.world.alive()),
               la.meter.measure(la.children, la.world, la.status))
    la.procs.stop(la.signals.hurry, lambda _procs: _ask_to_stop(la))
    _viewer_hook_stop(la)
    summary = _write_results(la, at)
    zenoh_auth.end_secrets(la.out, la.launch.keep_secrets, la.say)
    la.procs.end()
    _pictures_hook(la)
    la.bus.close()
    return summary


def _ask_to_stop(launcher) -> None:
    """The run's stop command to every robot and the world (not when hurried: reap signals them)."""
    if not launcher.bus.opened or launcher.signals.hurry:
        return
    try:
        launcher.tell_robots(CmdStop().encode())
        launcher.tell_world(CmdStop().encode())
    except Exception:  # noqa: BLE001
        pass


def _write_results(launcher, at: AtEnd) -> dict:
    """summary.json, robots.csv and the arrays (deploy/swarm_results.py) from what the run kept."""
    truth = rundir.read_world_truth(launcher.out)
    duration = (at.t_end - launcher.t_start) if launcher.t_start is not None else 0.0
    run = RunEnd(launcher.spec, launcher.config, launcher.gridmap.name, launcher.run_id, launcher.out, duration, truth,
                 launcher.world_status, launcher.world.pid if launcher.world else None, at.world_alive,
                 launcher.events_done, launcher.endpoint, launcher.signal_received, launcher.error,
                 extra=_summary_extra(launcher, truth))
    robots = robot_ends(launcher.children, launcher.history, launcher.fleet.previous, launcher.fleet.final_status,
                        at.alive, at.present)
    return write_results(run, robots, at.resources, lambda tot: _vibit_summary_hook(launcher, tot),
                         launcher.gridmap, launcher.maps)


def _vibit_summary_hook(launcher, tot: dict) -> dict:
    """What the signatures cost in bytes: every signed frame is SIGNED_EXTRA_BYTES longer."""
    from pherocom.transport.wire import SIGNED_EXTRA_BYTES

    signed = launcher.config.vibit_keys is not None
    extra = SIGNED_EXTRA_BYTES if signed else 0
    bpd = tot["bytes_sent"] / tot["disseminations"] if tot["disseminations"] else 0.0
    return {"signed": signed, "scheme": "ed25519" if signed else None, "bytes_per_frame": extra,
            "bytes_per_dissemination_unsigned": bpd - extra if bpd else 0.0,
            "signature_share": extra / bpd if bpd else 0.0}


def _summary_extra(launcher, truth: dict) -> dict:
    """The summary's launcher-side fields: world restarts (deploy/world_keeper.py), the control
    payloads the inbox dropped (deploy/swarm_inbox.py)."""
    return {**launcher.keeper.summary(truth), "control_dropped": dict(sorted(launcher.inbox.dropped.items()))}


# -- hooks into tools/ (viewer bridge, pictures); owned by tools/viewer.py, tools/plots.py --
def _viewer_hook_stop(launcher) -> None:
    """After the children ended: the bridge logs their last words, flushes and exits."""
    p = launcher.viewer
    if p is not None:
        from pherocom.tools.viewer import stop_viewer_process

        stop_viewer_process(p)


def _pictures_hook(launcher) -> None:
    """PNGs of the run directory (tools/plots.py), unless --no-plots."""
    if not launcher.launch.plots or not (launcher.out / rundir.WORLD_NPZ).exists():
        return
    try:
        from pherocom.tools.plots import write_run_pictures

        write_run_pictures(launcher.out)
    except Exception as e:  # noqa: BLE001 - pictures must never cost the run's results
        launcher.say(f"pherocom swarm: pictures failed: {type(e).__name__}: {e}")
