"""bench-swarm --profile: a robot's profile is cut into the stages of its step, each counted once."""

import cProfile
import json
import time

import numpy as np
import pytest

from pherocom.agent.vibit import AggregationFilter, Message
from pherocom.deploy.bench_profile import breakdown
from pherocom.transport.auth import PublicKeys, generate_keys, public_table
from pherocom.transport.link import Receiver
from pherocom.transport.wire import encode


@pytest.mark.slow  # 25 s from a fresh clone: a profiled robot's receive path (make test-slow)
def test_receive_path_lands_in_its_stages(tmp_path):
    free = np.ones((40, 40), bool)
    signers = generate_keys(range(1, 6))
    rx = Receiver(0, free, radius=5, run="r", auth=PublicKeys.from_table(public_table(signers)))
    frames = [encode(Message(s, c, (10, 10), 5, 5, np.full((11, 11), 0.5)), free, "r", signer=signers[s])
              for c in range(1, 41) for s in signers]
    far = [encode(Message(s, 100 + c, (35, 35), 30, 30, np.full((10, 10), 0.5)), free, "r", signer=signers[s])
           for c in range(40) for s in signers]
    filt = AggregationFilter(5)

    def steps():
        for i in range(40):
            for buf in frames[5 * i:5 * i + 5] + far[5 * i:5 * i + 5]:
                rx.offer(buf, 0.0, (10, 10))
            msgs = rx.ready(1.0)
            verdicts = []  # the model's verdicts (its merge is not profiled here)
            for m in msgs:
                verdicts.append((m, filt.verdict(m, (10, 10))))
                if verdicts[-1][1] == "accept":
                    filt.mark(m)
            rx.account(verdicts)

    prof = cProfile.Profile(time.thread_time)
    prof.runcall(steps)
    prof.dump_stats(str(tmp_path / "robot_0.prof"))
    (tmp_path / "robot_0.threads.json").write_text(json.dumps({"main": 1.0, "threads": {"1:rx-0": 0.25}}))
    b = breakdown(tmp_path, robot_steps=40, messages_heard=len(frames) + len(far))
    st = b["stages"]
    for stage in ("header decode and stateless checks (compiled)", "signature verify (Ed25519)", "payload decode",
                  "partition/freshness/loss checks, newest per sender", "latest per sender, model verdicts"):
        assert st[stage]["cpu_s"] > 0, stage
    assert st["zenoh threads (delivery, world callbacks, send)"]["cpu_s"] == 0.25
    assert st["merge (aggregate)"]["cpu_s"] == 0 and st["encode + sign"]["cpu_s"] == 0  # not run here
    # every profiled second in one stage: the stages add up to the profile plus zenoh's threads (up to
    # cProfile's own rounding of cumulative against internal times, about 1%)
    main = sum(s["cpu_s"] for k, s in st.items() if not k.startswith("zenoh"))
    assert abs(main - b["profiled_main_cpu_s"]) < 0.03 * b["profiled_main_cpu_s"]
    assert abs(sum(s["share"] for s in st.values()) - 1) < 1e-9
    # 200 frames in range were verified, the 200 out of range only had their header read
    assert rx.counters.dropped_range == 200 and rx.counters.aggregations == 200
