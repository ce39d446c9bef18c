"""The ``handrecon`` Typer app and :func:`main`, the console entry point.

No pipeline logic lives here or in the command modules beside it (one per command).
Every command's library entry point raises :class:`handrecon.core.errors.HandreconError`
for problems the user can fix; ``main`` turns those, usage mistakes and Ctrl-C into one
line on stderr and an exit code: 0 done, 2 bad input, 3 a bug, 130 interrupted.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer

from handrecon.core.errors import HandreconError, Interrupted

# rich_markup_mode=None: click's plain help, which shows flags as flags (typer's rich
# panels print "--no-render <bool>", "--help <bool>").
app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="3D hand reconstruction from two webcams and five fingertip colour markers.",
)

EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for a command ended by Ctrl-C


def _interrupted(detail: str = "") -> int:
    print(f"handrecon: interrupted{detail}", file=sys.stderr)
    return EXIT_INTERRUPTED


def _from_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by Ctrl-C: a KeyboardInterrupt raised while a C function
    ran (a signal handler runs between any two calls) reaches Python as that function's
    SystemError, with the interrupt as its cause."""
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _glob_hint(args: list[str]) -> str | None:
    """A hint when the shell expanded an unquoted glob into several file names after one
    option (``--left calib/left*.png`` -> ``--left calib/left01.png calib/left02.png ...``)."""
    for i, tok in enumerate(args):
        if not tok.startswith("--"):
            continue
        run = []
        for nxt in args[i + 1:]:
            if nxt.startswith("-"):
                break
            run.append(nxt)
        if len(run) >= 2 and sum(os.path.exists(r) for r in run) >= 2:
            names = [r for r in run if os.path.exists(r)]
            prefix = os.path.commonprefix(names)
            suffix = os.path.commonprefix([n[::-1] for n in names])[::-1]
            if len(prefix) + len(suffix) > min(len(n) for n in names):
                suffix = Path(names[0]).suffix
            pattern = f"{prefix}*{suffix}"
            return (f"{tok} got {len(run)} file names: the shell expanded a pattern; quote it "
                    f"so handrecon sees it, e.g. {tok} '{pattern}'")
    return None


def _usage_line(exc: Exception, args: list[str]) -> str:
    """One line for a click usage error (click's own form is three lines)."""
    message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
    ctx = getattr(exc, "ctx", None)
    where = f"{ctx.command_path} --help" if ctx is not None else "handrecon --help"
    if "unexpected extra argument" in message:
        hint = _glob_hint(args)
        if hint:
            return f"handrecon: error: {hint}"
    return f"handrecon: error: {message.rstrip('.')} (see '{where}')"


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one line on stderr and a non-zero exit for any failure."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        # Typer catches KeyboardInterrupt itself and, outside standalone mode, *returns*
        # 130 instead of raising: the return value is the exit status, not decoration.
        rv = app(args=args, prog_name="handrecon", standalone_mode=False)
    except Interrupted as exc:
        _interrupted(f": {exc}" if str(exc) else "")
        return exc.exit_code
    except HandreconError as exc:
        if exc.exit_code == 0:
            return 0
        print(f"handrecon: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return _interrupted()
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except Exception as exc:  # noqa: BLE001 - the contract is: never a traceback
        # Typer vendors click (typer._click in recent releases), so usage errors are
        # recognised by shape: they know how to show themselves.
        if callable(getattr(exc, "show", None)) and hasattr(exc, "exit_code"):
            print(_usage_line(exc, args), file=sys.stderr)
            return int(exc.exit_code)
        if type(exc).__name__ == "Abort" or _from_interrupt(exc):
            return _interrupted()
        if os.environ.get("HANDRECON_DEBUG"):
            raise
        print(f"handrecon: internal error: {type(exc).__name__}: {exc} "
              "(set HANDRECON_DEBUG=1 for a traceback)", file=sys.stderr)
        return 3
    if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
        return _interrupted() if rv == EXIT_INTERRUPTED else rv
    return 0


if __name__ == "__main__":
    sys.exit(main())
