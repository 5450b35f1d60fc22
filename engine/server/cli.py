"""``rigless serve`` and ``rigless keys``: the engine's own subcommands.

The client CLI (:mod:`clients.cli`) hands these to :func:`main` without importing anything
else of the engine, so client subcommands stay fast.
"""

import argparse

from engine.server.context import (MAX_BACKLOG_BYTES, MAX_FILE_BYTES, MAX_FRAMES, MAX_JOB_BYTES, MAX_JOB_RESULTS,
                                   MAX_JOBS, MAX_MESSAGE, MAX_RESULT_BYTES, MAX_VERTICES, RESULT_SECONDS, Limits)
from engine.wire import DEFAULT_ENDPOINT, DEFAULT_EVENTS

#: Subcommand -> one-line help, as ``rigless --help`` lists them.
SUBCOMMANDS = {"serve": "run the engine", "keys": "generate CURVE key pairs for a non-loopback engine"}


def parser(name):
    """The argument parser of subcommand ``name`` (``serve`` or ``keys``)."""
    p = argparse.ArgumentParser(prog=f"rigless {name}", description=SUBCOMMANDS[name])
    if name == "keys":
        p.add_argument("directory", help="where to write server and client key pairs")
        return p
    p.add_argument("--endpoint", default=DEFAULT_ENDPOINT, help="request socket (ROUTER)")
    p.add_argument("--events", default=DEFAULT_EVENTS, help="event socket (PUB)")
    p.add_argument("--state", help="directory for the journal and snapshots (durable state)")
    p.add_argument("--workspace", default=".", help="root that every file path must stay inside")
    p.add_argument("--plugins", action="append", metavar="DIR",
                   help="a directory of plugin modules/packages (repeatable); see docs/plugins.md")
    p.add_argument("--max-message", type=int, default=MAX_MESSAGE, help="largest request in bytes")
    p.add_argument("--max-vertices", type=int, default=MAX_VERTICES, help="largest mesh")
    p.add_argument("--max-jobs", type=int, default=MAX_JOBS, help="queued + running jobs allowed")
    p.add_argument("--max-frames", type=int, default=MAX_FRAMES, help="most frames of one animation job")
    p.add_argument("--max-job-bytes", type=int, default=MAX_JOB_BYTES,
                   help="largest estimated result of one job (frames x vertices x 3 coordinates), bytes")
    p.add_argument("--max-file-bytes", type=int, default=MAX_FILE_BYTES,
                   help="largest file a command reads (meshes, scenes, batch files), bytes")
    p.add_argument("--max-backlog-bytes", type=int, default=MAX_BACKLOG_BYTES,
                   help="bytes of replies held for a client that does not read them (then: overloaded)")
    p.add_argument("--max-job-results", type=int, default=MAX_JOB_RESULTS,
                   help="finished job results kept in memory (the oldest are evicted first)")
    p.add_argument("--max-result-bytes", type=int, default=MAX_RESULT_BYTES,
                   help="total bytes of finished job results kept in memory")
    p.add_argument("--result-seconds", type=float, default=RESULT_SECONDS,
                   help="seconds a finished job's result is kept")
    p.add_argument("--curve-secret", help="server .key_secret from `rigless keys` (needed off loopback)")
    p.add_argument("--curve-clients", help="directory of admitted client .key files")
    p.add_argument("--no-warm-up", dest="warm_up", action="store_false",
                   help="do not load the mesh readers and compiled kernels at start (the first requests then do)")
    return p


def main(name, argv):
    """Run subcommand ``name`` with arguments ``argv``; returns ``(exit status, text for stdout
    or None)``, which the client CLI prints."""
    opts = parser(name).parse_args(argv)
    if name == "keys":
        from engine.server.security import generate_keys

        paths = generate_keys(opts.directory)
        return 0, (f"server: --curve-secret {paths['server_secret']} --curve-clients {paths['clients_dir']}\n"
                   f"client: server public key {paths['server_public']}, client secret {paths['client_secret']}")
    from engine.server.server import Config, serve

    limits = Limits(max_message=opts.max_message, max_vertices=opts.max_vertices, max_jobs=opts.max_jobs,
                    max_frames=opts.max_frames, max_job_bytes=opts.max_job_bytes, max_file_bytes=opts.max_file_bytes,
                    max_backlog_bytes=opts.max_backlog_bytes,
                    max_job_results=opts.max_job_results,
                    max_result_bytes=opts.max_result_bytes, result_seconds=opts.result_seconds)
    return serve(Config(endpoint=opts.endpoint, events=opts.events, state=opts.state, workspace=opts.workspace,
                        plugins=opts.plugins, limits=limits, curve_secret=opts.curve_secret,
                        curve_clients=opts.curve_clients, warm_up=opts.warm_up)), None
