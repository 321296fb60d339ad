"""Zenoh's own access control for a run: the launcher's router admits only the run's users
(usrpwd, transport/credentials.py) and gives each role only the keys and message kinds it needs.

Roles are zenoh usernames: ``world``, ``operator`` (``pherocom ctl``), ``viewer`` (read only) and
``robot-<id>``, one per robot id the run may ever use (zenoh reads its ACL once, when the router
opens, so ids that ``--add``, ``ctl add`` and remote hosts bring are provisioned up front).

Rules are ALLOW rules over ``default_permission: "deny"``. What zenoh 1.10 checks (tested by
tests/test_swarm_acl.py on real processes; the README has the threat model):

* a rule matches a message only if one of its key expressions INCLUDES the message's key
  expression, so every child subscribes with the concrete run id, never ``pherocom/*/...``;
* ``put`` from P to subscriber S needs ``put`` ingress (P), ``declare_subscriber`` ingress (S)
  and ``put`` egress (S); a declared Publisher also needs ``declare_subscriber`` egress (P) on a
  key that includes S's subscription (``member-sub-egress`` on the run's root);
* a query answered by the launcher's own (router) session needs ``query`` ingress and
  ``reply`` egress; the launcher's own subscribers, publishers and queryables sit behind no link
  and are not filtered;
* a liveliness token needs ``liveliness_token`` ingress on its key (robot k: ``alive/robot/k/*``
  only); the launcher's liveliness subscriber is its own session's; a host block's user may
  subscribe (with history: a liveliness query) to its own robots' tokens only;
* peers link directly and bypass the router, so a secure run's children are clients only.

>>> a = policy("R", [0])
>>> a["default_permission"], sorted(s["id"] for s in a["subjects"])
('deny', ['operator', 'robot-0', 'viewer', 'world'])
>>> own = next(r for r in a["rules"] if r["id"] == "robot-0-put")
>>> own["messages"], own["flows"], own["key_exprs"][:2]
(['put'], ['ingress'], ['pherocom/R/robot/0/status', 'pherocom/R/robot/0/target'])
>>> robot_user(7), users_for([0, 1])
('robot-7', ['world', 'operator', 'viewer', 'robot-0', 'robot-1'])
>>> h = next(r for r in policy("R", [0, 1, 2], [(1, 2)])["rules"] if r["id"] == "host-0-sub")
>>> h["key_exprs"], users_for([1], hosts=1)[-1]
(['pherocom/R/robot/1/status', 'pherocom/R/robot/2/status', 'pherocom/R/world/status', 'pherocom/R/cmd/robots'], 'host-0')
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from pherocom.transport.keys import PREFIX, check_run

WORLD, OPERATOR, VIEWER = "world", "operator", "viewer"
ROBOT_PUTS = ("status", "target", "map", "agg")  # a robot's own robot/<id>/<topic> keys


def robot_user(robot_id: int) -> str:
    return f"robot-{int(robot_id)}"


def host_user(block: int) -> str:
    return f"host-{int(block)}"


def users_for(robot_ids: Iterable[int], hosts: int = 0) -> list[str]:
    """Every username of a run whose robots may have these ids, with ``hosts`` host blocks."""
    return [WORLD, OPERATOR, VIEWER] + [robot_user(r) for r in robot_ids] + [host_user(k) for k in range(hosts)]


def _rule(rid: str, messages: list[str], flows: list[str], keys: list[str]) -> dict:
    return {"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": keys}


def policy(run: str, robot_ids: Iterable[int], host_blocks: Sequence[Sequence[int]] = ()) -> dict:
    """The router's ``access_control`` block for run ``run`` with robots ``robot_ids``; a
    ``host-<k>`` user per host block (``pherocom host``) hears its own robots' statuses and
    liveliness tokens, the world's heartbeat and the stop to all robots, and sends nothing."""
    root = f"{PREFIX}/{check_run(run)}"
    rules = [
        # any member with a declared Publisher must learn which subscriptions exist on the run
        _rule("member-sub-egress", ["declare_subscriber"], ["egress"], [f"{root}/**"]),
        # children fetch the run's configuration from the launcher's queryable
        _rule("member-config", ["query"], ["ingress"], [f"{root}/config"]),
        _rule("member-config-reply", ["reply"], ["egress"], [f"{root}/config"]),
        # every robot hears the radio (its tiles), the world's poses and heartbeat, the launcher's
        # commands to all robots; what it is delivered is only what it subscribed to
        _rule("robots-sub", ["declare_subscriber"], ["ingress"],
              [f"{root}/vibit/**", f"{root}/cmd/robots", f"{root}/world/poses", f"{root}/world/status"]),
        _rule("robots-deliver", ["put"], ["egress"],
              [f"{root}/vibit/**", f"{root}/cmd/robots", f"{root}/world/poses", f"{root}/world/status"]),
        # the world: poses, status, every robot's arrival; it hears every target and cmd/world
        _rule("world-put", ["put"], ["ingress"], [f"{root}/world/poses", f"{root}/world/status",
                                                  f"{root}/robot/*/arrival"]),
        _rule("world-sub", ["declare_subscriber"], ["ingress"], [f"{root}/robot/*/target", f"{root}/cmd/world"]),
        _rule("world-deliver", ["put"], ["egress"], [f"{root}/robot/*/target", f"{root}/cmd/world"]),
        # the operator: ctl queries, answered by the launcher (``pherocom ctl`` without --run asks
        # pherocom/*/ctl/status to find the run, so that one wildcard query is allowed too)
        _rule("operator-ctl", ["query"], ["ingress"], [f"{root}/ctl/**", f"{PREFIX}/*/ctl/status"]),
        _rule("operator-ctl-reply", ["reply"], ["egress"], [f"{root}/ctl/**"]),
        # the viewer: read only
        _rule("viewer-sub", ["declare_subscriber"], ["ingress"], [f"{root}/**"]),
        _rule("viewer-deliver", ["put"], ["egress"], [f"{root}/**"]),
    ]
    subjects = [{"id": u, "usernames": [u]} for u in (WORLD, OPERATOR, VIEWER)]
    policies = [
        {"id": WORLD, "subjects": [WORLD], "rules": ["member-sub-egress", "member-config", "member-config-reply",
                                                     "world-put", "world-sub", "world-deliver"]},
        {"id": OPERATOR, "subjects": [OPERATOR], "rules": ["operator-ctl", "operator-ctl-reply"]},
        {"id": VIEWER, "subjects": [VIEWER], "rules": ["member-config", "member-config-reply", "viewer-sub",
                                                       "viewer-deliver"]},
    ]
    robots = []
    for rid in robot_ids:
        u, r = robot_user(rid), int(rid)
        own = [f"{root}/robot/{r}/arrival", f"{root}/cmd/robot/{r}"]  # the world's and the launcher's words to it
        rules += [_rule(f"{u}-put", ["put"], ["ingress"],
                        [f"{root}/robot/{r}/{t}" for t in ROBOT_PUTS] + [f"{root}/vibit/*/{r}"]),
                  # its presence: a liveliness token of its own id only (deploy/presence.py)
                  _rule(f"{u}-alive", ["liveliness_token"], ["ingress"], [f"{root}/alive/robot/{r}/*"]),
                  _rule(f"{u}-sub", ["declare_subscriber"], ["ingress"], own),
                  _rule(f"{u}-deliver", ["put"], ["egress"], own)]
        subjects.append({"id": u, "usernames": [u]})
        policies.append({"id": u, "subjects": [u], "rules": [f"{u}-put", f"{u}-alive", f"{u}-sub", f"{u}-deliver"]})
        robots.append(u)
    for k, block in enumerate(host_blocks):
        u = host_user(k)
        hears = [f"{root}/robot/{int(r)}/status" for r in block] + [f"{root}/world/status", f"{root}/cmd/robots"]
        tokens = [f"{root}/alive/robot/{int(r)}/*" for r in block]  # its robots' presence (deploy/presence.py)
        rules += [_rule(f"{u}-sub", ["declare_subscriber"], ["ingress"], hears),
                  _rule(f"{u}-deliver", ["put"], ["egress"], hears),
                  _rule(f"{u}-alive-sub", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"], tokens),
                  _rule(f"{u}-alive-deliver", ["liveliness_token"], ["egress"], tokens)]
        subjects.append({"id": u, "usernames": [u]})
        policies.append({"id": u, "subjects": [u], "rules": ["member-config", "member-config-reply", f"{u}-sub",
                                                             f"{u}-deliver", f"{u}-alive-sub", f"{u}-alive-deliver"]})
    if robots:
        policies.append({"id": "robots", "subjects": robots,
                         "rules": ["member-sub-egress", "member-config", "member-config-reply", "robots-sub",
                                   "robots-deliver"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
