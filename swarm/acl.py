"""The router's access control for a secure run (zenoh ``access_control``), by role.

Subjects are matched by the common name of the certificate a node presents over mutual TLS
(``cert_common_names``, see :mod:`swarm.certs`). Default deny; then:

* the world may put ``NS/world/**``, and hears the agents' commands;
* agent ``rX`` may put only ``NS/agent/rX/**`` and declare only its own liveliness token; it hears
  its own ``sense``, every agent's ``gossip`` and the world's end mark, and nothing else (no
  ``NS/world/truth``); it may query only its own sense history (``NS/world/rX/history``), which
  only the world answers;
* the logger hears ``NS/world/**`` and the agents' estimates; restarted, it queries what it missed
  (the world's sense and truth histories, every agent's estimate history, each answered only by
  its owner); the monitor (``swarm run``'s progress bar) hears the truth and the estimates;
  neither puts anything;
* everyone may follow the liveliness tokens of the run.

A zenoh ACL applies only on the node that configures it: the router enforces this for the clients
connected to it, which is why a secure run is clients through a router (a peer mesh has no such
choke point: each peer would have to enforce the whole policy itself).
"""

from __future__ import annotations

from typing import Any

from swarm.certs import NODE_IDS, common_name
from swarm.keys import KeySpace

LIVELINESS_IN = ["declare_liveliness_subscriber", "liveliness_query"]
LIVELINESS_OUT = ["liveliness_token", "reply"]


def _rule(rid: str, messages: list[str], flows: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": keys}


def _queries(name: str, asks: list[str], answers: list[str], keys: KeySpace,
             wildcards: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """Queries the subject may send (``asks``, and get the replies) or answer (``answers``);
    ``wildcards`` are further query keys over many nodes that reach it (its replies stay its own)."""
    rules = []
    if asks:
        rules += [_rule(f"{name}-ask", ["query"], ["ingress"], asks),
                  _rule(f"{name}-ask-reply", ["reply", "declare_queryable"], ["egress"], asks)]
    if answers:
        # the query may be a wildcard over every node's status (swarm status): a key the answer's
        # own does not include, so it is let through as such; the reply stays limited to ``answers``
        rules += [_rule(f"{name}-answer", ["declare_queryable", "reply"], ["ingress"], answers),
                  _rule(f"{name}-answer-query", ["query"], ["egress"], [*answers, keys.all_status, *wildcards])]
    return rules


def _node(name: str, puts: list[str], hears: list[str], token: str, keys: KeySpace) -> list[dict[str, Any]]:
    """What one subject may do: put ``puts`` (and be told of the subscriptions that want them, which
    a client needs before it sends: those may be wildcards over every robot), hear ``hears``,
    declare its liveliness ``token`` and follow the run's liveliness."""
    rules = [
        _rule(f"{name}-token", ["liveliness_token"], ["ingress"], [token]),
        _rule(f"{name}-alive", LIVELINESS_IN, ["ingress"], [keys.alive_all()]),
        _rule(f"{name}-alive-out", LIVELINESS_OUT, ["egress"], [keys.alive_all()]),
    ]
    if puts:
        wanted = [*puts, keys.all_gossip, keys.all_maps, keys.all_estimates, keys.all_cmds]
        rules += [_rule(f"{name}-put", ["put"], ["ingress"], puts),
                  _rule(f"{name}-put-interest", ["declare_subscriber"], ["egress"], wanted)]
    if hears:
        rules += [_rule(f"{name}-hear", ["declare_subscriber"], ["ingress"], hears),
                  _rule(f"{name}-hear-out", ["put"], ["egress"], hears)]
    return rules


def _ros2_rules(name: str, domain: int, namespace: str, robot: str) -> list[dict[str, Any]]:
    """``ros2.enabled``: agent ``robot`` also publishes its ROS 2 topics (``<domain>/<namespace>/
    <robot>/**``) and declares their rmw_zenoh liveliness tokens (of its own topics only)."""
    puts = [f"{domain}/{namespace}/{robot}/**"]
    tokens = [f"@ros2_lv/{domain}/*/*/*/NN/%/%{namespace}/{robot}",
              f"@ros2_lv/{domain}/*/*/*/MP/%/%{namespace}/{robot}/%{namespace}%{robot}%$*/*/*/*"]
    return [_rule(f"{name}-ros2-put", ["put"], ["ingress"], puts),
            _rule(f"{name}-ros2-token", ["liveliness_token"], ["ingress"], tokens)]


def access_control(keys: KeySpace, robots: list[str], ros2: tuple[int, str] | None = None,
                   revoked: frozenset[str] = frozenset()) -> dict[str, Any]:
    """The ``access_control`` section of the router's zenoh config; ``ros2``: ``(domain,
    namespace)`` when the agents publish ROS 2 topics too; ``revoked``: common names that get no
    subject at all (``swarm certs revoke``), so default deny refuses them everything."""
    ns = keys.ns
    nodes: dict[str, tuple[list[str], list[str], str]] = {
        common_name("world", NODE_IDS["world"]): ([f"{ns}/world/**"], [keys.all_cmds],
                                                   keys.alive("world", NODE_IDS["world"])),
        common_name("logger", NODE_IDS["logger"]): ([], [f"{ns}/world/**", keys.all_estimates],
                                                     keys.alive("logger", NODE_IDS["logger"])),
        common_name("monitor", NODE_IDS["monitor"]): ([], [keys.truth, keys.all_estimates],
                                                       f"{ns}/alive/monitor/{NODE_IDS['monitor']}"),
    }
    world = common_name("world", NODE_IDS["world"])
    # (asks, answers, wildcards): every node answers its own status queryable, the monitor
    # (swarm status) asks
    queries: dict[str, tuple[list[str], list[str], tuple[str, ...]]] = {
        world: ([], [keys.all_history, keys.truth_history, keys.status("world", NODE_IDS["world"])], ()),
        common_name("logger", NODE_IDS["logger"]): (
            [keys.all_history, keys.truth_history, keys.all_estimate_history],
            [keys.status("logger", NODE_IDS["logger"])], ()),
        common_name("monitor", NODE_IDS["monitor"]): ([keys.all_status], [], ()),
    }
    for rid in robots:
        hears = [keys.sense(rid), keys.all_gossip, keys.all_maps, keys.end]
        nodes[common_name("agent", rid)] = ([f"{ns}/agent/{rid}/**"], hears, keys.alive("agent", rid))
        # a restarted agent fetches its missed senses
        # a restarted logger asks every agent at once for its estimates
        queries[common_name("agent", rid)] = ([keys.history(rid)],
                                              [keys.estimate_history(rid), keys.status("agent", rid)],
                                              (keys.all_estimate_history,))
    rules, subjects, policies = [], [], []
    for name, (puts, hears, token) in nodes.items():
        if name in revoked:
            continue
        asks, answers, wildcards = queries.get(name, ([], [], ()))
        mine = _node(name, puts, hears, token, keys) + _queries(name, asks, answers, keys, wildcards)
        if ros2 is not None and name.startswith("agent-"):
            mine += _ros2_rules(name, *ros2, name.removeprefix("agent-"))
        rules += mine
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": name, "rules": [r["id"] for r in mine], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
