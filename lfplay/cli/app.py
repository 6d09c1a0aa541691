"""The ``lfplay`` command line.

    lfplay --help                      every command
    lfplay COMMAND --help              its arguments, with defaults

Exit codes: 0 ok; 2 bad usage or bad input (one line ``lfplay: error: ...`` on stderr, no
traceback); 1 an internal error, or an optional extra that is not installed (the message names
it and its pip command; set ``LFPLAY_DEBUG=1`` for the traceback of an internal error); 130
interrupted.

The parser is ``lfplay.cli.parser``, the command bodies ``lfplay.cli.commands`` (and
``lfplay.cli.info``), what they share ``lfplay.cli.common``.
"""

from __future__ import annotations

import os
import sys
import traceback

from lfplay.cli.commands import cmd_capture_blender
from lfplay.cli.common import PROG, Unavailable, UsageError, err, expand_paths, extra_missing, parse_focus, parse_size
from lfplay.cli.info import describe_asset
from lfplay.cli.parser import build_parser
from lfplay.errors import Error

__all__ = ["PROG", "build_parser", "describe_asset", "main", "parse_focus", "parse_size"]


def main(argv=None) -> int:
    """Run ``lfplay ARGV`` (default: ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_usage(sys.stderr)
            err(f"a command is required (see '{PROG} --help')")
            return 2
        expand_paths(args)
        if args.func is cmd_capture_blender:  # the rest goes to the Blender script
            return int(args.func(args, extra) or 0)
        if extra:
            parser.parse_args(argv)  # the usual error for unknown arguments
        return int(args.func(args) or 0)
    except (UsageError, Error) as e:
        err(str(e))
        return 2
    except OSError as e:
        err(f"{e.filename + ': ' if getattr(e, 'filename', None) else ''}{e.strerror or e}")
        return 2
    except Unavailable as e:
        err(str(e))
        return 1
    except KeyboardInterrupt:
        err("interrupted")
        return 130
    except SystemExit as e:  # --help / --version
        return e.code if isinstance(e.code, int) else 0
    except Exception as e:  # an internal error: a bug, not bad input
        missing = extra_missing(e) if isinstance(e, ImportError) else None
        if missing is not None:
            err(str(missing))
            return 1
        if os.environ.get("LFPLAY_DEBUG"):
            traceback.print_exc()
        err(f"internal error: {type(e).__name__}: {e} (set LFPLAY_DEBUG=1 for a traceback)")
        return 1


if __name__ == "__main__":
    sys.exit(main())
