"""``bench-swarm --profile``: where a robot process's CPU per FSM step goes.

Each robot of the run lives under cProfile timed by its main thread's CPU clock
(transport.node.run_maybe_profiled, switched on by PHEROCOM_PROFILE_DIR; nothing is timed
without it), and writes the CPU seconds of each of its threads at the end. Here the robots'
profiles are merged and cut into the stages of a step; zenoh's own threads (delivery into the
rings, the world's arrival and status callbacks, sending) are measured from /proc, not profiled.

The profiler's own cost falls mostly on small Python calls, so the profiled figures are higher
than an unprofiled run's; the shares say where the time goes.
"""

from __future__ import annotations

import json
import pstats
from pathlib import Path

_ROBOT, _RADIO, _LINK, _WIRE, _AGENT = "deploy/robot.py", "deploy/robot_radio.py", "transport/link.py", "transport/wire.py", "agent/robot.py"
_PUT = "<method 'put' of 'builtins.Publisher' objects>"
_FRAMES = "transport/frames.py"
_VERIFY = ("transport/auth.py", "verify")
_DECODE = [(_WIRE, "decode"), (_FRAMES, "decode_frame")]  # the Python decoder, and the compiled one


def _match(key, fns) -> bool:
    path, _, name = key
    return any(name == f and path.replace("\\", "/").endswith(p) for p, f in fns)


def _cum(stats: dict, *fns: tuple[str, str]) -> float:
    return sum(v[3] for k, v in stats.items() if _match(k, fns))


def _cum_from(stats: dict, fn: tuple[str, str], callers: list[tuple[str, str]], inside: bool = True) -> float:
    """Cumulative CPU of ``fn`` in calls made directly from (or, inside=False, not from) ``callers``."""
    return sum(ct for k, v in stats.items() if _match(k, [fn])
               for ck, (_, _, _, ct) in v[4].items() if _match(ck, callers) == inside)


def _stages(stats: dict) -> dict[str, float]:
    """CPU seconds of each stage of a step, each counted once (nested stages subtracted)."""
    offer = [(_LINK, "offer_many")]
    ready = [(_LINK, "ready"), (_LINK, "_take"), (_LINK, "take_new_epochs"), (_LINK, "account")]
    header = [(_WIRE, "decode_header"), (_FRAMES, "scan_joined")]
    reports = [(_ROBOT, "_report"), (_ROBOT, "status"), (_ROBOT, "start")]
    verify, decode = _cum(stats, _VERIFY), _cum(stats, *_DECODE)
    return {
        "ring drain (zenoh samples to bytes, key parse)": _cum(stats, (_RADIO, "drain")) - _cum(stats, *offer),
        "header decode and stateless checks (compiled)": _cum(stats, *header),
        "partition/freshness/loss checks, newest per sender": _cum(stats, *offer) - _cum(stats, *header) - verify
        - decode,
        "signature verify (Ed25519)": verify,
        "payload decode": decode,
        "latest per sender, model verdicts": _cum(stats, *ready),
        "merge (aggregate)": _cum(stats, (_AGENT, "aggregate")),
        "decide, deposit, evaporate, window": _cum(stats, (_AGENT, "cycle")) - _cum(stats, (_AGENT, "aggregate")),
        "occupied cells, pose, subscriptions": _cum(stats, ("deploy/robot_world.py", "occupied"), (_RADIO, "subscribe"),
                                                    (_AGENT, "move")),
        "encode + sign": _cum(stats, (_WIRE, "encode")),
        "status and map reports": _cum(stats, (_ROBOT, "_report")),
        "publish (zenoh put: ViBIT, target, agg)": _cum_from(stats, ("~", _PUT), reports, inside=False),
    }


def breakdown(prof_dir: str | Path, robot_steps: int, messages_heard: int) -> dict:
    """Stage -> CPU seconds over every profiled robot, plus per robot-step and per message heard."""
    d = Path(prof_dir)
    files = sorted(d.glob("robot_*.prof"))
    if not files:
        raise RuntimeError(f"no robot profiles in {d}")
    st = pstats.Stats(str(files[0]))
    for f in files[1:]:
        st.add(str(f))
    stats = st.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in stats.values())
    own = {k: max(0.0, v) for k, v in _stages(stats).items()}
    own["the step loop's other Python (events, clocks, waits)"] = max(0.0, total - sum(own.values()))
    main_proc = zen = 0.0
    for f in d.glob("robot_*.threads.json"):
        t = json.loads(f.read_text())
        main_proc += t.get("main") or 0.0
        zen += sum(t.get("threads", {}).values())
    own["zenoh threads (delivery, world callbacks, send)"] = zen
    cpu = sum(own.values())
    per_step = 1e3 / robot_steps if robot_steps else None
    per_msg = 1e6 / messages_heard if messages_heard else None
    return {
        "robots_profiled": len(files), "robot_steps": robot_steps, "messages_heard": messages_heard,
        "profiled_main_cpu_s": total, "main_thread_cpu_s": main_proc, "cpu_s": cpu,
        "stages": {k: {"cpu_s": v, "share": v / cpu if cpu else 0.0,
                       "ms_per_robot_step": v * per_step if per_step else None,
                       "us_per_message_heard": v * per_msg if per_msg else None} for k, v in own.items()},
    }


def print_breakdown(b: dict) -> None:
    steps, heard = b["robot_steps"], b["messages_heard"]
    print(f"[profile] {b['robots_profiled']} robots under cProfile (thread CPU), {steps} robot-steps, "
          f"{heard} messages heard ({heard / steps if steps else 0:.1f} per step); "
          f"{1e3 * b['cpu_s'] / steps if steps else 0:.2f} ms CPU per robot-step while profiled")
    print(f"  {'stage':<54} {'share':>6} {'ms/step':>8} {'us/msg heard':>13}")
    for name, s in sorted(b["stages"].items(), key=lambda kv: -kv[1]["cpu_s"]):
        ms, us = s["ms_per_robot_step"], s["us_per_message_heard"]
        print(f"  {name:<54} {100 * s['share']:5.1f}% {ms if ms is not None else 0:8.3f} "
              f"{us if us is not None else 0:13.1f}")
