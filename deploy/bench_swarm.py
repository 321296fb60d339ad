"""``pherocom bench-swarm``: the distributed runtime's performance figures on this machine.

Two real runs (processes, Zenoh, pymunk), one after the other:

1. *scale*: E4 with 36 robot processes plus the world server (r_t = 9 by default): steps per
   wall-clock second per robot (mean and slowest), CPU per robot-step, memory per process,
   ViBIT messages per second;
2. *bytes*: E4 with 12 robots at r_t = 13: bytes per dissemination and per aggregation (the
   paper reports about 644 and 306), and the signatures' share of them;
3. *auth*: in this process (timeit on CPU time, best of 5): Ed25519 sign and verify of one r_t = 13 frame,
   beside its encode and decode, with the load average (the machine may be shared).

``--floor`` then runs the *floor* of the scale run (deploy/floor.py): as many processes, launched
the same way (router, Zenoh configuration, credentials, ACL), doing only a robot's traffic at the
scale run's frame size, frames heard per step and steps per second, and prints both CPU figures
per robot-step (robot + router) and their ratio, the figure of merit of a robot process (issue 19).

``--sign-frames`` runs the swarms with per-frame signatures, for the comparison; ``--tls`` runs them
over TLS (``pherocom swarm --tls``: the router decrypts and encrypts every message it forwards,
so compare the CPU of the launcher+router per robot-step too). ``--profile`` runs
the scale run's robots under cProfile and prints where a robot's CPU per step goes
(deploy/bench_profile.py); its speed figures are then the profiled ones. For the issue's targets:
``--robots 100 --radius 13 --speedup 50 --duration 60 --skip-bytes`` and ``--robots 250
--duration 120 --skip-bytes``.

It is a benchmark, not a test: it prints the figures (``--json`` for a document) and exits 0
unless a run failed. Each run's directory is kept under ``--out``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, replace
import os
import sys
import time
import timeit
from pathlib import Path

from pherocom.agent.errors import UsageError
from pherocom.agent.radius import Radius
from pherocom.world.specs import Emulation, Floor, Network, Scenario, SwarmSpec

from .swarm import LaunchOptions, SwarmError, run_swarm


def _spec(args: argparse.Namespace, robots: int, radius: str, duration: float, out: Path) -> SwarmSpec:
    """One bench run: the swarm's defaults but for these (validated before any run starts)."""
    scenario = Scenario(env=args.env, robots=robots, radius=Radius.parse(radius, iaca=False), seed=args.seed)
    em = Emulation(speedup=args.speedup) if args.robot_nice is None else Emulation(speedup=args.speedup,
                                                                                   robot_nice=args.robot_nice)
    return SwarmSpec(scenario, em, Network(sign_frames=args.sign_frames),
                     duration=duration, out=str(out)).validate()


def floor_of(real: dict) -> Floor:
    """The floor shaped by a real run's figures (``_figures``): its mean frame, frames heard per
    robot-step, steps per second per robot.

    >>> floor_of({"bytes_per_dissemination": 212.4, "messages_heard": 5500, "robot_steps": 1000,
    ...           "steps_per_s_per_robot": 9.5})
    Floor(frame_bytes=212, heard=5.5, steps_per_s=9.5)
    """
    return Floor(frame_bytes=max(1, round(real["bytes_per_dissemination"])),
                 heard=round(real["messages_heard"] / real["robot_steps"], 2) if real["robot_steps"] else 0.0,
                 steps_per_s=max(0.1, float(real["steps_per_s_per_robot"] or 0.1)))


def merit(real: dict, floor: dict) -> dict:
    """CPU per robot-step of the real run and of its floor, robot and router (the launcher) each,
    and the ratio of their sums: how far a robot process is above what its traffic costs."""
    def total(r):
        a, b = r["cpu_ms_per_robot_step"], r["launcher_cpu_ms_per_robot_step"]
        return None if a is None or b is None else a + b

    t_real, t_floor = total(real), total(floor)
    return {"real_ms": t_real, "floor_ms": t_floor, "ratio": t_real / t_floor if t_real and t_floor else None,
            "robot_ratio": (real["cpu_ms_per_robot_step"] / floor["cpu_ms_per_robot_step"]
                            if real["cpu_ms_per_robot_step"] and floor["cpu_ms_per_robot_step"] else None)}


def _run(spec: SwarmSpec, quiet: bool, profile_dir: Path | None = None, tls: bool = False) -> dict:
    """One swarm run; with ``profile_dir`` its children profile themselves into it (they inherit
    the environment through the fork server the launcher starts)."""
    if profile_dir is not None:
        profile_dir.mkdir(parents=True, exist_ok=True)
        for f in (*profile_dir.glob("*.prof"), *profile_dir.glob("*.threads.json")):
            f.unlink()
        os.environ["PHEROCOM_PROFILE_DIR"] = str(profile_dir)
    load = os.getloadavg()[0]
    try:
        s = run_swarm(spec, LaunchOptions(quiet=quiet, tls=tls))
    except SwarmError as e:
        raise RuntimeError(f"bench run {Path(spec.out).name} failed: {e}") from None
    finally:
        os.environ.pop("PHEROCOM_PROFILE_DIR", None)
    s["load_avg_1min"] = [round(load, 2), round(os.getloadavg()[0], 2)]
    return s


def _figures(s: dict) -> dict:
    r, res = s["rates"], s["resources"]
    return {
        "env": s["env"], "robots": s["robots_total"], "radius": s["radius"], "speedup": s["speedup"],
        "duration_s": round(s["duration_s"], 2), "sim_seconds": round(s["sim_seconds"], 1),
        "effective_speedup": s["world"].get("effective_speedup"),
        "task_points": s["task_points"], "robot_steps": s["robot_steps"],
        "steps_per_s_per_robot": r["steps_per_s_per_robot"], "steps_per_s_per_robot_min": r["steps_per_s_per_robot_min"],
        "cpu_ms_per_robot_step": res["cpu_ms_per_robot_step"],
        # the router (in the launcher) and the world, per robot-step of the run
        "launcher_cpu_ms_per_robot_step": _per_step(res.get("launcher_cpu_run_s"), s["robot_steps"]),
        "world_cpu_ms_per_robot_step": _per_step(res.get("world_cpu_run_s"), s["robot_steps"]),
        "tls": s.get("connect", "").startswith("tls/"),
        "world_cpu_share": (res["world_cpu_run_s"] / s["duration_s"]) if res.get("world_cpu_run_s") and s["duration_s"] else None,
        "robot_rss_mb_mean": res["robot_rss_mb_mean"], "robot_rss_mb_max": res["robot_rss_mb_max"],
        "robot_private_mb_mean": res.get("robot_uss_mb_mean"), "messages_heard": s["messages_heard"],
        "world_rss_mb": res["world_rss_mb"], "launcher_rss_mb": res["launcher_rss_mb"],
        "disseminations_per_s": r["disseminations_per_s"], "messages_heard_per_s": r["messages_heard_per_s"],
        "aggregations_per_s": r["aggregations_per_s"],
        "bytes_per_dissemination": s["bytes_per_dissemination"], "bytes_per_aggregation": s["bytes_per_aggregation"],
        "bytes_aggregated_per_cycle": s["bytes_aggregated_per_cycle"],
        "dropped": s["dropped"], "alive": sum(p["alive"] for p in s["per_robot"]),
        "vibit_auth": s.get("vibit_auth"), "run_dir": s["run_dir"], "load_avg_1min": s.get("load_avg_1min"),
    }


def _per_step(cpu_s: float | None, steps: int) -> float | None:
    return 1000 * cpu_s / steps if cpu_s is not None and steps else None


def auth_costs(number: int = 300) -> dict:
    """Microseconds per call (best of 5 repeats of ``number``) on a realistic frame: the r_t = 13
    window around robot 0 of an E4 run of the mass engine (12 robots, 3,000 steps), signed, as a
    robot sends and checks it."""
    import numpy as np

    from pherocom.agent.vibit import Message
    from pherocom.transport.auth import PublicKeys, generate_keys, public_table
    from pherocom.transport.wire import decode, decode_header, encode
    from pherocom.world.maps import load_env
    from pherocom.world.mass import MassConfig, run_one

    free = load_env("E4").free
    res = run_one(MassConfig.of(env="E4", robots=12, strategies="552", radius=13, seeds=(1,), steps=3000,
                                record_trails=True), 1)
    y, x = (int(v) for v in res.trails[-1, 0])
    y0, x0 = max(0, y - 13), max(0, x - 13)
    vals = res.heatmaps[0].astype(np.float64)[y0:y + 14, x0:x + 14]
    msg = Message(0, 5000, (x, y), x0, y0, vals)
    signer = generate_keys([0])[0]
    keys = PublicKeys.from_table(public_table({0: signer}))
    buf = encode(msg, free, "bench", signer=signer)
    hd = decode_header(buf)
    body = buf[:hd.signed_len]
    load_before = os.getloadavg()[0]

    def us(fn) -> float:  # CPU time of this process, not wall time: other processes' load does not count
        return min(timeit.repeat(fn, number=number, repeat=5, timer=time.process_time)) / number * 1e6

    out = {"frame_bytes": len(buf), "sign_us": us(lambda: signer.sign(body)),
           "verify_us": us(lambda: keys.verify(buf, hd)),
           "encode_unsigned_us": us(lambda: encode(msg, free, "bench")),
           "decode_us": us(lambda: decode(buf, free, hd))}
    out["load_avg_1min"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]  # before, after
    out["cpu_count"] = os.cpu_count()
    return out


def bench_main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if args.skip_scale and args.skip_bytes:
        raise UsageError("--skip-scale and --skip-bytes leave nothing to measure")
    for flag, v in (("--robots", args.robots), ("--bytes-robots", args.bytes_robots)):
        if v < 1:
            raise UsageError(f"{flag} must be >= 1, got {v}")
    for flag, v in (("--duration", args.duration), ("--bytes-duration", args.bytes_duration)):
        if not (v > 0 and v < float("inf")):  # 0 would be a run until stopped
            raise UsageError(f"{flag} must be > 0 seconds, got {v}")
    runs = {}
    if not args.skip_scale:
        runs["scale"] = _spec(args, args.robots, args.radius, args.duration, out / "scale")
    if not args.skip_bytes:
        runs["bytes"] = _spec(args, args.bytes_robots, args.bytes_radius, args.bytes_duration, out / "bytes")
    from .bench_step import step_costs

    results = {"auth": auth_costs(), "step": step_costs()}
    prof_dir = out / "profile" if args.profile else None
    try:
        for name, spec in runs.items():
            results[name] = _figures(_run(spec, args.quiet, prof_dir if name == "scale" else None, args.tls))
        if args.floor and "scale" in results:
            fl = floor_of(results["scale"])
            spec = replace(runs["scale"], floor=fl, out=str(out / "floor")).validate()
            results["floor"] = {**_figures(_run(spec, args.quiet, None, args.tls)), "floor": asdict(fl)}
            results["merit"] = merit(results["scale"], results["floor"])
        if prof_dir is not None and "scale" in results:
            from .bench_profile import breakdown

            r = results["scale"]
            results["profile"] = breakdown(prof_dir, r["robot_steps"], r["messages_heard"])
    except RuntimeError as e:
        print(f"pherocom bench-swarm: error: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    f = lambda v, nd=1: "-" if v is None else f"{v:.{nd}f}"  # noqa: E731
    a, prof, mer = results.pop("auth"), results.pop("profile", None), results.pop("merit", None)
    st = results.pop("step")
    print(f"[auth] in-process CPU time, best of 5: Ed25519 sign {a['sign_us']:.0f} us, verify {a['verify_us']:.0f} us per "
          f"{a['frame_bytes']}-byte frame (encode {a['encode_unsigned_us']:.0f} us, decode {a['decode_us']:.0f} us); "
          f"load average {a['load_avg_1min'][0]:.1f} -> {a['load_avg_1min'][1]:.1f} on {a['cpu_count']} cores")
    print(f"[step] a robot's own step work in this process (no zenoh; {st['frames_per_step']} frames of "
          f"{st['frame_bytes']} bytes heard and aggregated per step, E4, r_t 13): {st['total_us']:.0f} us per robot-step "
          f"= receive {st['receive_us']:.0f} + model {st['model_us']:.0f} + encode {st['encode_us']:.0f}")
    for name, r in results.items():
        print(f"[{name}] {r['env']}, {r['robots']} robot processes + world, r_t = {r['radius']}, speedup {r['speedup']:g} "
              f"(effective {f(r['effective_speedup'])}), {r['duration_s']:.1f} s wall, {r['sim_seconds']:.0f} s sim, "
              f"{r['alive']}/{r['robots']} alive, task-points {r['task_points']}, load average "
              f"{r['load_avg_1min'][0]:.1f} -> {r['load_avg_1min'][1]:.1f}{' (PROFILED)' if prof and name == 'scale' else ''}")
        print(f"  steps/s per robot: mean {f(r['steps_per_s_per_robot'])}, slowest {f(r['steps_per_s_per_robot_min'])}")
        print(f"  CPU per robot-step: {f(r['cpu_ms_per_robot_step'], 2)} ms in the robot, "
              f"{f(r['launcher_cpu_ms_per_robot_step'], 2)} ms in the launcher+router, "
              f"{f(r['world_cpu_ms_per_robot_step'], 2)} ms in the world; world CPU {f(r['world_cpu_share'], 2)} cores"
              f"{'; over TLS' if r['tls'] else ''}")
        print(f"  memory per robot: private {f(r['robot_private_mb_mean'])} MB, RSS {f(r['robot_rss_mb_mean'])} MB "
              f"(max {f(r['robot_rss_mb_max'])}); world RSS {f(r['world_rss_mb'])} MB, launcher+router "
              f"{f(r['launcher_rss_mb'])} MB")
        print(f"  ViBIT messages/s: published {f(r['disseminations_per_s'])}, delivered {f(r['messages_heard_per_s'])}, "
              f"aggregated {f(r['aggregations_per_s'])}")
        print(f"  bytes per dissemination {f(r['bytes_per_dissemination'])} (paper ~644); per aggregation: "
              f"{f(r['bytes_per_aggregation'])} per accepted message, {f(r['bytes_aggregated_per_cycle'])} per robot "
              f"cycle (paper ~306, which fits the per-cycle reading: see deploy/swarm.py)")
        va = r.get("vibit_auth") or {}
        print("  ViBIT frames: " + (f"signed, +{va['bytes_per_frame']} bytes each = {100 * va['signature_share']:.1f}% "
                                    f"of a dissemination ({f(va['bytes_per_dissemination_unsigned'])} unsigned)"
                                    if va.get("signed") else "unsigned (origins vouched by the router's ACL)"))
    if mer is not None:
        fl, sc = results["floor"], results["scale"]
        print(f"[merit] {sc['robots']} robots: CPU per robot-step (robot + launcher/router) {f(mer['real_ms'], 2)} ms "
              f"against the floor's {f(mer['floor_ms'], 2)} ms ({fl['floor']['frame_bytes']}-byte frames, "
              f"{fl['floor']['heard']:g} heard per step, {fl['floor']['steps_per_s']:.1f} steps/s; the floor ran "
              f"{f(fl['steps_per_s_per_robot'])}): ratio {f(mer['ratio'], 2)} (robot alone {f(mer['robot_ratio'], 2)})")
    if prof is not None:
        from .bench_profile import print_breakdown

        print_breakdown(prof)
    return 0


def add_bench_command(subparsers) -> None:
    p = subparsers.add_parser("bench-swarm", help="benchmark the distributed swarm (36 robot processes on E4, bytes at r_t 13)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="E4")
    p.add_argument("--robots", type=int, default=36)
    p.add_argument("--radius", default="9")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--bytes-robots", type=int, default=12)
    p.add_argument("--bytes-radius", default="13")
    p.add_argument("--bytes-duration", type=float, default=30.0)
    p.add_argument("--speedup", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--robot-nice", type=int, default=None,
                   help="nice value of the robot processes (default: the swarm's); higher leaves the world more CPU")
    p.add_argument("--out", default="runs/bench-swarm")
    p.add_argument("--skip-scale", action="store_true")
    p.add_argument("--skip-bytes", action="store_true")
    p.add_argument("--sign-frames", action="store_true", help="run the swarms with per-frame Ed25519 signatures")
    p.add_argument("--tls", action="store_true", help="run the swarms over TLS (pherocom swarm --tls)")
    p.add_argument("--floor", action="store_true",
                   help="after the scale run, run its floor (processes doing only a robot's traffic) and print the ratio")
    p.add_argument("--profile", action="store_true",
                   help="profile the scale run's robots (cProfile on thread CPU) and print where a step's CPU goes")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=bench_main)
    return p
