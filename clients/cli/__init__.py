"""The ``rigless`` command line: call any engine command, and the common flows, over the protocol.

Imports stay light (numpy, msgpack, pyzmq and :mod:`engine.wire`) so every subcommand starts
fast. The subcommands that are not clients of a running engine (``serve``, ``keys``,
``batch``) belong to the engine and are handed over whole to their modules in
:data:`ENGINE_SUBCOMMANDS`, which load only then and return their exit status and the text
this module prints. The client subcommands are in
:mod:`clients.cli.commands`; each returns its result map and a line for people, and
``--json`` prints the map instead.
"""

import argparse
import importlib
import os
import re
import sys

from clients.cli import commands
from engine.wire import DEFAULT_ENDPOINT, DEFAULT_EVENTS, endpoints

#: Subcommand -> (module whose ``main(name, argv)`` runs it, one-line help).
ENGINE_SUBCOMMANDS = {
    "serve": ("engine.server.cli", "run the engine"),
    "keys": ("engine.server.cli", "generate CURVE key pairs for a non-loopback engine"),
    "batch": ("engine.batch.cli", "run a batch job file (scenes x walk variations x outputs) on Dask, in-process"),
}

EXAMPLES = """\
examples:
  rigless serve --state ./state --workspace .          run an engine (loopback only)
  rigless scene load scenes/biped_walk.json            load a ready scene (meshes, handles, poses)
  rigless walk biped --in-place                        walk it with the scene's stored walk settings
  rigless load hero hero.glb                           a character as artists ship it (glTF, VRM, OBJ...)
  rigless rig humanoid hero                            handles, joints, walk and posing poses, from its skin
  rigless retarget hero walk.bvh --in-place            play a motion clip on it through its handles
  rigless review                                       a page to play, scrub, compare and note jobs
  rigless load arm meshes/arm.obj                      load a mesh from the workspace
  rigless select arm hand --sphere 0.4,0.1,0,0.08      make handle 'hand' from a sphere
  rigless paint arm hand --at 120 --radius 0.05 --value 0.5
  rigless pose arm wave --handles hand --rotate 0,0,1,45
  rigless blend arm wave=0.5                           deform to a pose blend
  rigless drag arm hand 120 -0.5,0.2,0                 drag vertex 120 of 'hand' to a point
  rigless list poses arm                               meshes, handles, poses or jobs
  rigless export 3f2a out/walk.usdc --start-frame 1001 write a finished job to a file
  rigless batch walks.toml --workers 4                 scenes x walk variations on Dask (no engine needed)
  rigless call mesh.list --json                        any protocol command ...

Every client subcommand takes --json (print the result map as JSON) and the endpoint options.
Endpoints default to @requests (requests) and @events (events), or $RIGLESS_ENDPOINT
and $RIGLESS_EVENTS. The protocol is documented in docs/protocol.md.
""".replace("@requests", DEFAULT_ENDPOINT).replace("@events", DEFAULT_EVENTS)


class Parser(argparse.ArgumentParser):
    """An argument parser that reads ``-0.3,0,1`` as a value, not as an option.

    argparse only takes plain negative numbers (``-3``, ``-.5``) for values; our coordinates are
    comma-separated lists, so anything starting with ``-`` and a digit or point is a value.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def main(argv=None):
    try:
        return _run(sys.argv[1:] if argv is None else list(argv))
    except BrokenPipeError:  # the reader (e.g. `| head`) left: say nothing more, as other tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


def _run(argv):
    if argv and argv[0] in ENGINE_SUBCOMMANDS:
        status, text = importlib.import_module(ENGINE_SUBCOMMANDS[argv[0]][0]).main(argv[0], argv[1:])
        if text:
            print(text, flush=True)
        return status
    parser = _parser()
    opts = parser.parse_args(argv)
    if opts.command is None:
        parser.print_help()
        return 2
    from clients.python.client import Client, RemoteError

    try:
        with Client(opts.endpoint, opts.events, timeout=opts.timeout) as client:
            result, text = opts.run(client, opts)
    except RemoteError as exc:
        print(f"rigless: {exc.code}: {exc.message}", file=sys.stderr)
        return 3 if exc.code == "timeout" else 1
    except commands.JobFailed as exc:
        print(f"rigless: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    print(commands.as_json(result) if opts.json else text, flush=True)
    return 0


def _parser():
    parser = Parser(prog="rigless", description="Skeleton-free pose editing engine and client.",
                    epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    common = Parser(add_help=False)
    endpoint, events = endpoints()
    common.add_argument("--endpoint", default=endpoint, help="engine request endpoint")
    common.add_argument("--events", default=events, help="engine event endpoint")
    common.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for a reply (default 60)")
    common.add_argument("--json", action="store_true", help="print the result map as JSON (arrays as lists)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help) in ENGINE_SUBCOMMANDS.items():
        sub.add_parser(name, help=help, add_help=False)  # handed to the engine's module before parsing
    for name, run, help, example, arguments in commands.SUBCOMMANDS:
        p = sub.add_parser(name, help=help, description=f"{help}\n\nexample:\n  {example}", parents=[common],
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(run=run)
        arguments(p)
    return parser
