"""``swarm router``: a zenoh router in a Python process (no zenohd binary needed)."""

from __future__ import annotations

import logging

from swarm.acl import access_control
from swarm.certs import revoked_names
from swarm.keys import KeySpace
from swarm.proc import install_stop_handlers, process_usage, write_stats
from swarm.scenario import Scenario
from swarm.status import serve
from swarm.transport import Endpoints, open_session

log = logging.getLogger("router")


def main(sc: Scenario, ep: Endpoints, stats_file: str | None = None) -> int:
    stop = install_stop_handlers()
    keys = KeySpace(sc.ns_name)
    # a secure run: this router is where access control is enforced (swarm.acl)
    ros2 = (sc.ros2.domain_id, sc.ros2_namespace) if sc.ros2.enabled else None
    extra: dict[str, object] = {}
    if ep.tls is not None:
        revoked = frozenset(revoked_names(ep.tls.ca.parent))
        if revoked:
            log.warning("refusing revoked certificates: %s", ", ".join(sorted(revoked)))
        extra = {"access_control": access_control(keys, sc.robots.ids, ros2, revoked)}
    with open_session(Endpoints("router", ep.listen, ep.connect, ep.multicast, ep.config_file,
                                extra=extra, tls=ep.tls)) as s:
        token = s.liveliness().declare_token(keys.alive("router", "z0"))
        status = serve(s, keys, "router", "z0", lambda: None)
        log.info("router listening on %s", list(ep.listen))
        stop.wait()
        status.undeclare()
        token.undeclare()
    write_stats(stats_file, process_usage())
    return 0
