#!/usr/bin/env python3
"""Print the argument tables of ``docs/protocol.md``, generated from the command declarations
(:mod:`engine.wire.commands`), or put them into the file between its markers.

Usage: ``.venv/bin/python scripts/protocol_tables.py [--write docs/protocol.md]``
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from engine.wire.commands import tables, with_tables  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", metavar="FILE", type=Path, help="rewrite FILE's generated section")
    opts = parser.parse_args()
    if opts.write is None:
        sys.stdout.write(tables())
    else:
        opts.write.write_text(with_tables(opts.write.read_text(encoding="utf-8")), encoding="utf-8")


if __name__ == "__main__":
    main()
