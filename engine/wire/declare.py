"""How a protocol command is declared: its arguments' names, types, ranges, defaults and help.

One :class:`Command` per protocol command (:mod:`engine.wire.commands` holds them all) is the
single description of its arguments. The engine reads every request through it at the
protocol boundary (:meth:`engine.server.protocol.Args.read`: presence, type, range, choices,
arrays decoded, defaults filled), the argument tables of ``docs/protocol.md`` are generated
from it (:func:`markdown`), and the ``rigless`` CLI builds its options from it
(``clients/cli/options.py``). Plain data: importing it costs nothing and needs nothing but the
standard library, so thin clients use it too.

Examples
--------
>>> steps = Arg("steps", "int", "number of steps", default=4, minimum=1)
>>> steps.shown_type(), steps.shown_default()
('integer ≥ 1', '4')
"""

from dataclasses import dataclass

#: ``Arg.default`` of an argument a request must give.
REQUIRED = "<required>"

#: Argument types: what a request may send for each.
TYPES = {
    "str": "string", "bool": "true \\| false", "int": "integer", "number": "number",
    "names": "[names]", "map": "map", "list": "list", "array": "array", "ids": "vertex ids",
    "arrays": "{name: array}", "any": "any",
}


@dataclass(frozen=True)
class Arg:
    """One argument of a command.

    ``type`` is a key of :data:`TYPES`; ``default`` is filled in when the request leaves the
    argument out (``None``: left out stays absent; :data:`REQUIRED`: ``missing_argument``).
    Numbers take ``minimum``/``maximum`` (inclusive) and ``positive``; strings ``choices``;
    arrays a ``shape`` (``None`` for any length; integer ``ids`` default to ``(k,)``). A value that breaks them gets the error
    ``code`` (default ``bad_argument``). ``shows`` replaces the type column of the docs for
    arguments of several forms (``type`` ``"any"``, checked by the command itself); ``flag`` is
    the CLI's spelling when it is not ``--name-with-dashes``.
    """

    name: str
    type: str
    help: str = ""
    default: object = None
    minimum: float = None
    maximum: float = None
    positive: bool = False
    choices: tuple = ()
    shape: tuple = None
    code: str = "bad_argument"
    shows: str = None
    flag: str = None

    def __post_init__(self):
        if self.type not in TYPES:
            raise ValueError(f"argument '{self.name}': unknown type {self.type!r}")

    @property
    def required(self):
        return self.default == REQUIRED

    def shown_type(self):
        """The type column of the docs: ``integer ≥ 1``, ``"bind" | "node"``, ``(3,)``..."""
        if self.shows:
            return self.shows
        if self.choices:
            return " \\| ".join(f'"{c}"' for c in self.choices)
        if self.type in ("array", "ids"):
            shape = self.shape or (None,)
            dims = "(" + ",".join("k" if d is None else str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"
            return dims if self.type == "array" else f"vertex ids {dims}"
        text = TYPES[self.type]
        if self.type in ("int", "number"):
            bounds = [b for b in ("> 0" if self.positive else None,
                                  None if self.minimum is None else f"≥ {self.minimum:g}",
                                  None if self.maximum is None else f"≤ {self.maximum:g}") if b]
            text = f"{text} {', '.join(bounds)}" if bounds else text
        return text

    def shown_default(self):
        """The default column of the docs: ``required``, ``—`` (optional, none) or the value."""
        if self.required:
            return "required"
        if self.default is None:
            return "—"
        if isinstance(self.default, bool):
            return "true" if self.default else "false"
        if isinstance(self.default, str):
            return f'"{self.default}"'
        return f"{self.default:g}" if isinstance(self.default, float) else str(self.default)


@dataclass(frozen=True)
class Command:
    """A protocol command: ``name``, a one-line ``summary``, its :class:`Arg` s and, with
    ``open``, arguments it passes on undeclared (a plugin's parameters, renderer options)."""

    name: str
    summary: str
    args: tuple = ()
    open: bool = False

    def __post_init__(self):
        names = [a.name for a in self.args]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: an argument is declared twice")

    def arg(self, name):
        """The :class:`Arg` called ``name`` (``KeyError`` if it is not declared)."""
        for a in self.args:
            if a.name == name:
                return a
        raise KeyError(f"{self.name} has no argument '{name}'")


def markdown(commands):
    """The argument tables of ``docs/protocol.md`` for ``commands`` (:class:`Command` s), as text."""
    out = []
    for c in commands:
        out += [f"#### `{c.name}`", "", c.summary + (" Other arguments are passed on (see the command)." if c.open else ""), ""]
        if c.args:
            out += ["| argument | type | default | meaning |", "|---|---|---|---|"]
            out += [f"| `{a.name}` | {a.shown_type()} | {a.shown_default()} | {a.help} |" for a in c.args]
        else:
            out.append("No arguments.")
        out.append("")
    return "\n".join(out)
