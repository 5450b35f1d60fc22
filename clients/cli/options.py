"""CLI options made from the protocol's declarations (:mod:`engine.wire.commands`).

:func:`declare` adds one option per declared argument of a protocol command to a subcommand's
parser: ``--step-length`` for ``step_length`` (or the declaration's ``flag``), its type,
choices and help from the declaration. :func:`sent` turns the parsed options back into the
protocol arguments to send: comma-separated numbers into arrays, names into lists, flags into
booleans; an option left out is not sent, so the engine's default (or the mesh's stored
settings) applies.

Examples
--------
>>> import argparse
>>> parser = argparse.ArgumentParser()
>>> declare(parser, "walk", "steps", "direction", "in_place")
>>> sent(parser.parse_args(["--steps", "2", "--direction", "1,0,0"]))
{'steps': 2, 'direction': [1.0, 0.0, 0.0]}
"""

import argparse
import json

from engine.wire.commands import COMMANDS

#: Metavars of small arrays by length: what a user types.
METAVARS = {2: "A,B", 3: "X,Y,Z"}


def flag(arg):
    """The option string of declared argument ``arg``."""
    return arg.flag or "--" + arg.name.replace("_", "-")


def declare(parser, command, *names, defaults=None, negatable=()):
    """Add options for the declared arguments ``names`` of protocol ``command`` to ``parser``;
    ``defaults`` gives the CLI's own defaults where they differ from the engine's, and the
    flags named in ``negatable`` come with a ``--no-`` twin (``--volume`` / ``--no-volume``:
    neither given, the engine's default or the mesh's stored setting applies)."""
    defaults = defaults or {}
    for name in names:
        arg = COMMANDS[command].arg(name)
        option = _option(arg, defaults.get(name))
        if name in negatable:
            option["action"] = argparse.BooleanOptionalAction
        parser.add_argument(flag(arg), dest=name, **option)
    parser.set_defaults(_sent=(parser.get_default("_sent") or ()) + tuple((command, n) for n in names))


def _option(arg, default):
    """argparse keywords of one declared argument."""
    shown = f" (default {default})" if default is not None else ""
    if arg.type == "bool":
        off = arg.default is True  # a flag that turns an engine default off, e.g. --no-handles
        return {"action": "store_false" if off else "store_true", "default": True if off else None,
                "help": f"{arg.help} (on by default; this flag turns it off)" if off else arg.help}
    option = {"help": arg.help + shown, "default": default, "required": arg.required}
    if arg.type in ("int", "number"):
        option["type"] = int if arg.type == "int" else float
    elif arg.choices:
        option["choices"] = arg.choices
    elif arg.type == "array":
        option["metavar"] = METAVARS.get(arg.shape[0], "N,...")
    elif arg.type in ("names", "list"):
        option["metavar"] = "NAME,..."
    elif arg.type == "any":
        option["metavar"] = "VALUE"
    return option


def sent(opts):
    """``{argument: value}`` of the declared options given in ``opts`` (parsed), ready to send."""
    out = {}
    for command, name in getattr(opts, "_sent", ()):
        value = getattr(opts, name)
        if value is not None:
            out[name] = _value(COMMANDS[command].arg(name), value)
    return out


def _value(arg, text):
    """The protocol value of a parsed option: arrays and names from comma-separated text,
    ``any`` as JSON when it parses (``2``, ``[0, 1]``) and as a string otherwise."""
    if arg.type == "array":
        return floats(text, arg.shape[0], flag(arg))
    if arg.type in ("names", "list"):
        return [name for name in text.split(",") if name]
    return json_or_text(text) if arg.type == "any" else text


def json_or_text(text):
    """``text`` as JSON when it parses (``2``, ``[0, 1]``, ``true``), else the text itself."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def floats(text, count, what):
    """``count`` comma-separated numbers from ``text``, or exit with a message naming ``what``."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        wanted = "a number" if count == 1 else f"{count} comma-separated numbers"
        raise SystemExit(f"rigless: {what} needs {wanted}, got '{text}'")
    return values

