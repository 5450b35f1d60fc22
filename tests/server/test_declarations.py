"""One declaration per command: the engine, ``docs/protocol.md`` and the CLI agree with it."""

import ast
import inspect
import re

import pytest

from engine.core.motion.animation import DEFAULT_FPS
from engine.core.motion.gait import walk
from engine.core.poses.posespace import MODES, SETTLE_BUDGET_MS
from engine.core.deformation.deformer import MAX_REFINE
from engine.errors import ArgumentError
from engine.render.review import CAMERAS
from engine.server.commands import builtin_commands
from engine.server.commands.quality import MOVING_SOLVES, REFINE_BUDGET_MS
from engine.server.context import MAX_FPS, MAX_STEPS
from engine.server.protocol import Args
from engine.wire.commands import COMMANDS, WALK_ARGS, with_tables
from tests.helpers import REPO, documented_commands

PROTOCOL = REPO / "docs" / "protocol.md"


def test_every_built_in_command_is_declared_once_and_documented():
    assert sorted(COMMANDS) == builtin_commands().names()
    assert documented_commands() == set(COMMANDS)


def test_the_protocol_documents_argument_tables_are_the_generated_ones():
    text = PROTOCOL.read_text()
    assert with_tables(text) == text, "run: python scripts/protocol_tables.py --write docs/protocol.md"
    for command in COMMANDS.values():
        for arg in command.args:
            assert f"| `{arg.name}` | {arg.shown_type()} | {arg.shown_default()} | {arg.help} |" in text


def handler_reads():
    """``{command: {argument names its handler reads as args[...]}}``, from the handlers' source."""
    reads = {}
    for path in (REPO / "engine" / "server" / "commands").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.FunctionDef):
                continue
            names = [d.args[0].value for d in node.decorator_list if isinstance(d, ast.Call)
                     and getattr(d.func, "id", None) == "command"]
            if names:
                reads[names[0]] = {n.slice.value for n in ast.walk(node) if isinstance(n, ast.Subscript)
                                   and getattr(n.value, "id", None) == "args" and isinstance(n.slice, ast.Constant)}
    return reads


def test_handlers_read_only_declared_arguments():
    reads = handler_reads()
    assert set(reads) == set(COMMANDS)
    undeclared = {cmd: sorted(names - {a.name for a in COMMANDS[cmd].args}) for cmd, names in reads.items()}
    assert {cmd: names for cmd, names in undeclared.items() if names} == {}
    assert sum(map(len, reads.values())) > 60  # the handlers take their arguments this way


def test_an_undeclared_name_is_a_programming_error_not_a_silent_none():
    args = Args.read(COMMANDS["mesh.get"], {"mesh": "m"})
    with pytest.raises(KeyError):
        args["deformd"]


@pytest.mark.parametrize("cmd, values, code", [
    ("mesh.load", {"path": "a.obj"}, "missing_argument"),
    ("mesh.load", {"mesh": "m", "path": "a.obj", "pose": "rest"}, "bad_argument"),
    ("handle.paint", {"mesh": "m", "handle": "h", "at": 0, "radius": -1}, "selection_bad_radius"),
    ("walk", {"mesh": "m", "steps": 0}, "walk_bad_steps"),
    ("walk", {"mesh": "m", "direction": [1, 2]}, "walk_bad_direction"),
    ("drag", {"mesh": "m", "constraints": [], "budget_ms": 5000}, "bad_argument"),
    ("render", {"mesh": "m", "outputs": {}, "size": [float("nan"), 1]}, "render_bad_spec"),
    ("deform", {"mesh": "m", "transforms": {}, "refine_budget_ms": 0}, "bad_refine_budget"),
])
def test_the_declaration_gives_each_bad_value_its_code(cmd, values, code):
    with pytest.raises(ArgumentError) as info:
        Args.read(COMMANDS[cmd], values)
    assert info.value.code == code


def test_reading_converts_and_fills_defaults():
    args = Args.read(COMMANDS["mesh.upload"], {"mesh": "m", "vertices": [[0, 0, 0]] * 3, "faces": [[0, 1, 2.0]]})
    assert args["vertices"].shape == (3, 3) and args["faces"].dtype.kind == "i" and args["pin_unconstrained"] is False
    args = Args.read(COMMANDS["drag"], {"mesh": "m", "constraints": [], "budget_ms": 20})
    assert (args["mode"], args["budget_ms"], args["chain"], args["bounds"]) == ("step", 20.0, True, None)


def test_declared_defaults_and_ranges_are_the_engines_own():
    drag, deform = COMMANDS["drag"], COMMANDS["deform"]
    assert drag.arg("budget_ms").default == SETTLE_BUDGET_MS and drag.arg("mode").choices == MODES
    assert deform.arg("refine_budget_ms").default == REFINE_BUDGET_MS
    assert f"at most {MOVING_SOLVES:g} bare solves" in deform.arg("refine_budget_ms").help
    assert f"..{MAX_REFINE}" in deform.arg("refine").shows
    assert COMMANDS["animate"].arg("fps").default == COMMANDS["motion.retarget"].arg("fps").default == DEFAULT_FPS
    assert set(COMMANDS["render"].arg("camera").choices) == set(CAMERAS)
    walk_args = {a.name: a for a in WALK_ARGS}
    assert walk_args["steps"].maximum == MAX_STEPS and walk_args["fps"].maximum == MAX_FPS
    defaults = {name: p.default for name, p in inspect.signature(walk).parameters.items()}
    assert set(walk_args) <= set(defaults)
    stated = {a.name: float(m.group(1)) for a in WALK_ARGS if (m := re.search(r"\(default (-?[\d.]+)\)", a.help))}
    assert stated and all(stated[name] == defaults[name] for name in stated), stated


#: Declared arguments the CLI spells its own way: ``--bounds none``, ``--map CLIP=RIG,...``,
#: ``--size WxH``, ``--rotate AX,AY,AZ,DEG`` with ``--center``, ``--at VERTEX|X,Y,Z``.
CLI_OWN = {("drag", "bounds"), ("motion.retarget", "map"), ("render", "size"), ("pose.step", "rotate"),
           ("handle.paint", "at")}


def test_the_cli_options_are_the_declared_ones():
    from clients.cli import _parser
    from clients.cli.options import flag

    subparsers = next(a for a in _parser()._actions if a.dest == "command").choices
    generated = 0
    for name, parser in subparsers.items():
        pairs = parser.get_default("_sent") or ()
        commands = {command for command, _ in pairs}
        for action in parser._actions:
            if not action.option_strings:
                continue
            owners = [c for c in commands if any(a.name == action.dest for a in COMMANDS[c].args)]
            if not owners:
                continue
            arg = COMMANDS[owners[0]].arg(action.dest)
            if (owners[0], action.dest) in CLI_OWN:
                continue
            assert (owners[0], action.dest) in pairs, f"rigless {name} {action.option_strings}: not from the declaration"
            negated = [] if len(action.option_strings) == 1 else ["--no-" + flag(arg)[2:]]   # --volume/--no-volume
            assert action.option_strings == [flag(arg)] + negated and action.help.startswith(arg.help), (name, action.dest)
            assert tuple(action.choices or ()) == arg.choices or arg.type == "bool", (name, action.dest)
            generated += 1
    assert generated > 40
