"""MineSAR actors: N processes, each stepping K envs and feeding a learner over Zenoh.

    python -m actors --connect tcp/HOST:7447 --run-id NAME --num-actors N --envs-per-actor K \
        [--auth CREDENTIALS_FILE] [--tls TLS.yaml]

The env (layout, randomisation, vehicle) is the learner's: it comes with the weights, so an
actor needs no env flag. The env flags below only state what this actor expects: one that
contradicts the learner's run is refused (exit status 2) with a message naming the difference.

Actor processes start with the spawn context (a Zenoh session does not survive fork).
This supervisor restarts an actor that dies and stops them all on Ctrl-C or SIGTERM.
"""
from __future__ import annotations

import argparse
import logging
import os
import re
import signal
import socket
import sys
import time

from actors.pacing import FLEET_STEPS_PER_VERSION, fleet_share

log = logging.getLogger("minesar.actors")


def build_parser() -> argparse.ArgumentParser:
    from minesar.machine import default_layout
    ap = argparse.ArgumentParser(prog="python -m actors", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", action="append", default=None,
                    help="learner endpoint, e.g. tcp/10.0.0.5:7447 (repeatable; default tcp/127.0.0.1:7447)")
    ap.add_argument("--run-id", required=True, help="the learner's run id")
    procs, envs = default_layout()
    ap.add_argument("--num-actors", type=int, default=procs,
                    help="actor processes (default: cores - 1 = %(default)s; the learner keeps a core)")
    ap.add_argument("--envs-per-actor", type=int, default=envs,
                    help="envs per actor (default: 16 for one actor, else 8 = %(default)s)")
    e = ap.add_argument_group("env expectations (the env itself comes from the learner)")
    e.add_argument("--layout", default=None, help="refuse to run unless the learner's layout is this one")
    rnd = e.add_mutually_exclusive_group()
    for name in ("obstacles", "layout", "mine"):
        rnd.add_argument(f"--randomize-{name}", action="store_const", dest="randomize", const=name,
                         help=f"refuse to run unless the learner's run randomises the {name}")
    rnd.add_argument("--no-randomize", action="store_const", dest="randomize", const="none",
                     help="refuse to run unless the learner's layout is fixed")
    e.add_argument("--randomize-vehicle", action="store_const", const=True, default=None,
                   help="refuse to run unless the learner's run randomises the vehicle")
    ap.add_argument("--horizon", type=int, default=64, help="steps per segment (default: %(default)s)")
    ap.add_argument("--actor-prefix", default=None,
                    help="actor ids are PREFIX-0..N-1 (default: the --auth user name, else host name); with "
                         "--auth the ids must start with 'USER-': the learner accepts a user's data only there")
    ap.add_argument("--seed", type=int, default=None, help="base seed (default: from the actor id)")
    ap.add_argument("--auth", default=None, help="file with one 'user:password' line (zenoh usrpwd)")
    ap.add_argument("--tls", default=None, help="YAML with root_ca, cert, key, mtls")
    ap.add_argument("--no-restart", action="store_true", help="do not restart an actor that dies")
    ap.add_argument("--status-every", type=float, default=5.0, help="seconds between status messages")
    ap.add_argument("--fleet-steps-per-version", type=int, default=None,
                    help="samples all actors of the run together collect on one policy version, of the agent the "
                         "learner is short of, before they wait for the learner's next weights, so what they send "
                         "stays fresh (0: no limit; default: the pace the learner's weights ask for, 1.5 x its "
                         f"largest buffer_size, or {FLEET_STEPS_PER_VERSION} from a learner that sends none)")
    ap.add_argument("--fleet-actors", type=int, default=None,
                    help="actors in the whole run, over every machine, that share that budget "
                         "(default: --num-actors, i.e. this machine's only)")
    ap.add_argument("--pace-patience", type=float, default=30.0,
                    help="seconds an actor waits for newer weights before it goes on anyway (default: %(default)s)")
    return ap


def _prefix() -> str:
    host = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname())[:40].strip("-.") or "host"
    return f"{host}-{os.getpid()}"


def env_flags(args: argparse.Namespace) -> dict:
    """The env fields this actor's command line stated (EnvConfig names), and nothing else."""
    out: dict = {}
    if args.layout is not None:
        out["layout"] = args.layout
    if args.randomize is not None:
        out["randomize"] = args.randomize
    if args.randomize_vehicle is not None:
        out["randomize_vehicle"] = True
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from minesar.sim import LayoutError, load_layout
    from minesar.wire.security import actor_ids_allowed, credentials_user, zenoh_config
    from minesar.wire.session import spawn_context
    from minesar.wire.topics import validate_actor_id, validate_run_id
    from actors.actor import EXIT_ENV_CONFLICT, ActorOptions, actor_main
    connect = args.connect or ["tcp/127.0.0.1:7447"]
    try:
        user = credentials_user(args.auth) if args.auth else None
        prefix = args.actor_prefix or user or _prefix()
        if args.num_actors < 1 or args.envs_per_actor < 1:
            raise ValueError("--num-actors and --envs-per-actor must be >= 1")
        if (args.fleet_steps_per_version is not None and args.fleet_steps_per_version < 0) or args.pace_patience <= 0:
            raise ValueError("--fleet-steps-per-version must be >= 0 and --pace-patience > 0")
        fleet = args.fleet_actors if args.fleet_actors is not None else args.num_actors
        if fleet < args.num_actors:
            raise ValueError(f"--fleet-actors {fleet} is fewer than this machine's --num-actors {args.num_actors}")
        share = (None if args.fleet_steps_per_version is None
                 else fleet_share(args.fleet_steps_per_version, fleet, args.envs_per_actor * args.horizon))
        validate_run_id(args.run_id)
        ids = [validate_actor_id(f"{prefix}-{i}") for i in range(args.num_actors)]
        if user is not None:
            actor_ids_allowed(user, ids)
        if args.layout is not None:
            load_layout(args.layout)
        zenoh_config(connect=connect, auth_credentials=args.auth, tls=args.tls)  # refuse bad files now
    except (ValueError, FileNotFoundError, LayoutError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    base_seed = args.seed if args.seed is not None else (abs(hash(prefix)) % 100_000) * 1000
    ctx = spawn_context()
    opts = [ActorOptions(actor_id=aid, run_id=args.run_id, connect=connect,
                         envs=args.envs_per_actor, seed=base_seed + 101 * i, horizon=args.horizon,
                         auth=args.auth, tls=args.tls, status_every_s=args.status_every,
                         steps_per_version=share, fleet_actors=fleet, pace_patience_s=args.pace_patience,
                         env_flags=env_flags(args))
            for i, aid in enumerate(ids)]
    procs = [None] * len(opts)
    restarts = [0] * len(opts)
    stopping = False
    refused = False

    def _stop(signum, frame):  # noqa: ARG001
        nonlocal stopping
        stopping = True
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)

    def start(i: int) -> None:
        o = opts[i]
        if restarts[i]:
            o.seed += 7919  # fresh episodes after a restart
        p = ctx.Process(target=actor_main, args=(o,), name=o.actor_id)
        p.start()
        procs[i] = p

    for i in range(len(opts)):
        start(i)
    log.info("started %d actors (%s) -> %s, run %s", len(opts), ", ".join(ids), ",".join(connect), args.run_id)
    while not stopping:
        time.sleep(0.5)
        for i, p in enumerate(procs):
            if p is not None and not p.is_alive() and not stopping:
                if p.exitcode == EXIT_ENV_CONFLICT:
                    # its flags contradict the learner's env: a restart would be refused again
                    log.error("actor %s refused (env flags contradict the learner's run); stopping all actors",
                              opts[i].actor_id)
                    stopping = refused = True
                    break
                if args.no_restart:
                    log.warning("actor %s exited (%s)", opts[i].actor_id, p.exitcode)
                    procs[i] = None
                    continue
                restarts[i] += 1
                log.warning("actor %s died (exit %s); restart %d", opts[i].actor_id, p.exitcode, restarts[i])
                start(i)
        if all(p is None for p in procs):
            break
    for p in procs:
        if p is not None and p.is_alive():
            p.terminate()  # SIGTERM: the actor closes its session and liveliness token
    for p in procs:
        if p is not None:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
    return 2 if refused else 0


if __name__ == "__main__":
    sys.exit(main())
