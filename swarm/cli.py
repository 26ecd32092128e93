"""The ``swarm`` command (SPEC section 1). Exit codes: 0 ok, 2 invalid input, 1 other failure."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

from agents.realtime import Budgets
from swarm.errors import InputError, SwarmError
from swarm.heap import keep_large_blocks
from swarm.lifeline import die_with_parent
from swarm.scenario import Scenario, load_scenario


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse's own errors are invalid input: exit 2
        self.print_usage(sys.stderr)
        print(f"error: arguments: {message}", file=sys.stderr)
        raise SystemExit(2)


def _net_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--mode", choices=["peer", "client"], help="zenoh mode (default: the scenario's)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh locator to listen on")
    p.add_argument("--listen-none", action="store_true", help="listen on nothing")
    p.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh locator to connect to")
    p.add_argument("--zenoh-config", metavar="FILE", help="a JSON5 zenoh config file as the base")
    p.add_argument("--log", metavar="FILE", help="log file (default: stderr)")
    p.add_argument("--stats", metavar="FILE", help="write counters as JSON at exit")
    p.add_argument("--certs", metavar="DIR", help="security.tls: the `swarm certs` folder (default: the scenario's)")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swarm-hgprl")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="swarm", description="HGP-RL: Wi-Fi RSSI relative localization over zenoh")
    ap.add_argument("--version", action="version", version=f"swarm {_version()}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="launch every process of a scenario on this machine")
    r.add_argument("scenario")
    r.add_argument("--out", type=Path)
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    r.add_argument("--viewer", action="store_true", help="open the rerun viewer and stream the run to it live")
    r.add_argument("--viewer-url", metavar="URL",
                   help="stream live to a rerun viewer already running (rerun+http://HOST:PORT/proxy)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    st = sub.add_parser("status", help="list the live processes of a run (or of every run) behind an endpoint")
    st.add_argument("scenario", nargs="?", help="scenario YAML file (default: every run's namespace)")
    st.add_argument("--connect", required=True, metavar="ENDPOINT", help="a router's or the world's locator")
    st.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    st.add_argument("--certs", metavar="DIR", help="security.tls: the folder with a monitor certificate")
    st.add_argument("--json", action="store_true")
    v = sub.add_parser("validate", help="check a scenario and print it resolved")
    v.add_argument("scenario")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    _net_args(sub.add_parser("router", help="a zenoh router"))
    w = sub.add_parser("world", help="the world simulation process")
    _net_args(w)
    w.add_argument("--wait-logger", action="store_true", help="wait for a logger before tick 0")
    w.add_argument("--deadline", type=float, default=10.0, help="lockstep seconds per tick before a miss")
    w.add_argument("--checkpoint", metavar="FILE",
                   help="journal each tick's state to FILE; if FILE exists, resume from it (a restart)")
    a = sub.add_parser("agent", help="one robot's agent")
    _net_args(a)
    a.add_argument("--robot", required=True)
    a.add_argument("--rrd", help="write this agent's GP maps and HGP windows to a rerun file")
    a.add_argument("--recording-id")
    a.add_argument("--viewer-url", metavar="URL", help="also stream the maps live to this rerun viewer")
    a.add_argument("--peer-deadline", type=float, default=5.0)
    a.add_argument("--refit-budget", type=float, metavar="MS", default=Budgets.refit_ms_per_sample,
                   help=f"real time: refit worker CPU per sample, ms (default {Budgets.refit_ms_per_sample:g}; "
                   "swarm run shares the machine)")
    a.add_argument("--gossip-budget", type=float, metavar="PER_S", default=Budgets.gossip_per_s,
                   help=f"real time: peers' gossips taken in per second (default {Budgets.gossip_per_s:g}; "
                   "swarm run shares the machine)")
    a.add_argument("--first-fit-spread", type=int, metavar="SAMPLES", default=Budgets.first_fit_spread,
                   help="real time: the first refit waits a seed-dependent part of this many samples "
                   f"(default {Budgets.first_fit_spread}; swarm run spreads the swarm's over the machine's idle CPU)")
    a.add_argument("--checkpoint", metavar="FILE",
                   help="journal samples to FILE as they come; if FILE exists, resume from it (a restart)")
    a.add_argument("--sched-batch", action="store_true",
                   help="Linux: run as a batch task (SCHED_BATCH), which a waking world or router preempts; "
                   "swarm run sets it: many agents share the machine with the clock")
    a.add_argument("--sense", choices=["world", "ros2"], default="world",
                   help="where the robot's odometry and RSSI come from (ros2: ROS 2 topics via rmw_zenoh)")
    a.add_argument("--odom-topic", metavar="T", help="--sense ros2: nav_msgs/msg/Odometry topic (default /<ID>/odom)")
    a.add_argument("--rssi-topic-prefix", metavar="P",
                   help="--sense ros2: std_msgs/msg/Float32 RSSI on P/<ap> (default /<ID>/rssi)")
    a.add_argument("--heading-topic", metavar="T",
                   help="--sense ros2: std_msgs/msg/Float32 compass, rad (default: the odometry's yaw)")
    lg = sub.add_parser("logger", help="record truth and estimates to a run folder")
    _net_args(lg)
    lg.add_argument("--out", type=Path, required=True)
    lg.add_argument("--recording-id")
    lg.add_argument("--viewer-url", metavar="URL", help="also stream the recording live to this rerun viewer")
    lg.add_argument("--rrd-name", default="recording.rrd")
    lg.add_argument("--append", action="store_true",
                    help="a restarted logger: add to the CSV files already in --out (a fresh recording part)")
    b = sub.add_parser("bench", help="benchmarks and paper reproduction")
    b.add_argument("experiment", choices=["core", "ap", "relative", "calibration", "accuracy", "scalability",
                                          "rendezvous", "load", "real", "ros2", "byzantine", "all"])
    b.add_argument("--json", action="store_true")
    b.add_argument("--trials", type=int)
    b.add_argument("--ticks", type=int,
                   help="relative/accuracy: run length (default: the scenario's); scalability: 900")
    b.add_argument("--scenarios", default=None,
                   help="accuracy: comma-separated scenario names from scenarios/ (default paper_3robots,realistic,"
                        "three_aps); real: datasets (default ble-tracks,hgprl-lab); load: only these scenarios' cases")
    b.add_argument("--variants", default=None,
                   help="relative/accuracy: which of ours,paper,path_loss to run (ours always, for the oracle); "
                        "real: of ours,ours_no_alignment,paper,paper_wide,path_loss (default all); "
                        "scalability: of explore,random_walk (default explore)")
    b.add_argument("--out", type=Path, default=Path("results"))
    ce = sub.add_parser("certs", help="a CA and per-node certificates for mutual TLS")
    cs = ce.add_subparsers(dest="certs_command", required=True, parser_class=_Parser)
    ci = cs.add_parser("init", help="a new certificate authority in DIR")
    ci.add_argument("dir", type=Path)
    ci.add_argument("--force", action="store_true", help="overwrite an existing CA")
    cis = cs.add_parser("issue", help="a certificate for node ROLE-ID, signed by DIR's CA")
    cis.add_argument("dir", type=Path)
    cis.add_argument("role")
    cis.add_argument("id")
    cis.add_argument("--host", action="append", default=[], help="a host name or IP the node is reached at")
    cis.add_argument("--force", action="store_true", help="overwrite existing files")
    cr = cs.add_parser("revoke", help="refuse node ROLE-ID from now on (routers read it when they start)")
    cr.add_argument("dir", type=Path)
    cr.add_argument("role")
    cr.add_argument("id")
    ev = sub.add_parser("evaluate", help="write summary.json for a run folder and print the table")
    ev.add_argument("run_dir", type=Path)
    ev.add_argument("--json", action="store_true", help="print summary.json instead of the table")
    ex = sub.add_parser("export", help="a run folder as a rosbag2 (MCAP) for ROS 2 tools (SPEC section 7)")
    ex.add_argument("run_dir", type=Path)
    ex.add_argument("--out", type=Path, help="the bag folder to create (default RUN_DIR/rosbag2)")
    rp = sub.add_parser("replay", help="run every robot's estimator over a recording (SPEC section 6)")
    rp.add_argument("files", nargs="+", type=Path, help="the recording's CSV files")
    rp.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    rp.add_argument("--scenario", default=None, help="scenario whose settings to use (dt, arena, agent)")
    rp.add_argument("--truth", type=Path, help="starts.csv: robot,x_m,y_m,heading_rad in the common frame")
    rp.add_argument("--starts", type=Path, help=argparse.SUPPRESS)  # the first replay's name of --truth
    rp.add_argument("--aps", type=Path, help="aps.csv: ap,x_m,y_m[,z_m] in the common frame")
    rp.add_argument("--json", action="store_true", help="print SPEC section 6's JSON object")
    return ap


def _scenario(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario, args.overrides)


def _endpoints(args: argparse.Namespace, sc: Scenario):
    import dataclasses

    from swarm.transport import endpoints_from

    listen = [] if args.listen_none else args.listen
    ep = endpoints_from(sc.network, mode=args.mode, listen=listen, connect=args.connect,
                        config_file=args.zenoh_config)
    if not sc.security.tls:
        return ep
    from swarm.certs import NODE_IDS, node_files

    folder = args.certs or sc.security.certs
    if folder is None:
        raise InputError("security.certs: expected a `swarm certs` folder (or --certs DIR) with tls on, got null")
    role = args.command
    ident = args.robot if role == "agent" else NODE_IDS[role]
    return dataclasses.replace(ep, tls=node_files(Path(folder), role, ident))


STATUS_JOIN_MS = 5000  # swarm status fails fast on an endpoint nobody listens on


def _status(args: argparse.Namespace) -> int:
    from swarm.certs import NODE_IDS, node_files
    from swarm.keys import KeySpace
    from swarm.status import main as status_main
    from swarm.transport import Endpoints

    sc = _scenario(args) if args.scenario else None
    ns = KeySpace(sc.ns_name).ns if sc is not None else "swarm/*"
    folder = args.certs or (sc.security.certs if sc is not None else None)
    tls = node_files(Path(folder), "monitor", NODE_IDS["monitor"]) if folder else None
    ep = Endpoints("client", (), (args.connect,), False, tls=tls,
                   extra={"connect/timeout_ms": STATUS_JOIN_MS, "connect/exit_on_failure": True})
    return status_main(ep, ns, args.json)


def dispatch(args: argparse.Namespace) -> int:
    cmd = args.command
    if cmd == "validate":
        sc = _scenario(args)
        print(sc.to_yaml(), end="")
        return 0
    if cmd == "run":
        from swarm.launcher import run

        sc = _scenario(args)
        if args.out is not None and args.out.exists() and any(args.out.iterdir()):
            raise InputError(f"--out: expected a new or empty folder, got {str(args.out)!r} (not empty)")
        return run(sc, args.out, viewer=args.viewer, quiet=args.quiet, viewer_url=args.viewer_url)
    if cmd == "certs":
        from swarm import certs

        if args.certs_command == "init":
            files = certs.init_ca(args.dir, force=args.force)
            print(f"CA: {files.cert} (key {files.key}, mode 0600)")
        elif args.certs_command == "revoke":
            entries = certs.revoke(args.dir, args.role, args.id)
            print(f"revoked {certs.common_name(args.role, args.id)}: {len(entries)} revoked in "
                  f"{args.dir / certs.REVOKED_FILE} and {args.dir / certs.CRL_FILE}; restart the router(s) to apply")
        else:
            files = certs.issue(args.dir, args.role, args.id, tuple(args.host), force=args.force)
            print(f"{certs.common_name(args.role, args.id)}: {files.cert} (key {files.key}, mode 0600)")
        return 0
    if cmd == "evaluate":
        import json

        from swarm.evaluation import format_table, write_summary

        summary = write_summary(args.run_dir)
        print(json.dumps(summary, indent=2, allow_nan=True) if args.json else format_table(summary))
        return 0
    if cmd == "status":
        return _status(args)
    if cmd == "bench":
        from swarm.experiments.bench import main as bench_main

        keep_large_blocks()  # its in-process parts refit
        return bench_main(args)
    if cmd == "export":
        from swarm.ros2.export import main as export_main

        return export_main(args.run_dir, args.out)
    if cmd == "replay":
        from swarm.experiments.replay import main as replay_main

        keep_large_blocks()
        return replay_main(args)
    sc = _scenario(args)
    from swarm.proc import setup_logging

    setup_logging(f"{cmd}", args.log)
    ep = _endpoints(args, sc)
    if cmd == "router":
        from swarm.router import main as router_main

        return router_main(sc, ep, args.stats)
    if cmd == "world":
        from sim_world.process import WorldOptions
        from sim_world.process import main as world_main

        return world_main(sc, ep, WorldOptions(deadline_s=args.deadline, wait_logger=args.wait_logger,
                                               stats_file=args.stats, checkpoint=args.checkpoint))
    if cmd == "agent":
        from agents.process import AgentOptions
        from agents.process import main as agent_main

        if args.robot not in sc.robots.ids:
            raise InputError(f"--robot: expected one of {sc.robots.ids}, got {args.robot!r}")
        for flag, ok, want, got in (("--refit-budget", args.refit_budget > 0, "> 0", args.refit_budget),
                                    ("--gossip-budget", args.gossip_budget > 0, "> 0", args.gossip_budget),
                                    ("--first-fit-spread", args.first_fit_spread >= 1, ">= 1", args.first_fit_spread)):
            if not ok:
                raise InputError(f"{flag}: expected {want}, got {got}")
        return agent_main(sc, args.robot, ep, AgentOptions(peer_deadline_s=args.peer_deadline,
                                                           stats_file=args.stats, rrd=args.rrd,
                                                           recording_id=args.recording_id,
                                                           budgets=Budgets(args.refit_budget, args.gossip_budget,
                                                                           args.first_fit_spread),
                                                           sched_batch=args.sched_batch,
                                                           checkpoint=args.checkpoint, viewer_url=args.viewer_url,
                                                           sense=args.sense, odom_topic=args.odom_topic,
                                                           rssi_prefix=args.rssi_topic_prefix,
                                                           heading_topic=args.heading_topic))
    if cmd == "logger":
        from swarm.logger import LoggerOptions
        from swarm.logger import main as logger_main

        return logger_main(sc, args.out, ep, LoggerOptions(recording_id=args.recording_id,
                                                           rrd_name=args.rrd_name, stats_file=args.stats,
                                                           append=args.append, viewer_url=args.viewer_url))
    raise AssertionError(cmd)


def main(argv: list[str] | None = None) -> int:
    die_with_parent()  # started by a swarm process (a bench, the launcher): end with it
    args = build_parser().parse_args(argv)
    try:
        return dispatch(args)
    except InputError as exc:
        for line in exc.problems:
            print(f"error: {line}", file=sys.stderr)
        return 2
    except SwarmError as exc:  # any other failure: exit 1 with the message, never a traceback
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
