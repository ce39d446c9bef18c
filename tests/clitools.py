"""Helpers for the tests that use handrecon as a user does (tests/test_cli_*.py).

``cli`` runs the real ``handrecon.cli.main`` in this process (stdout and stderr captured);
``spawn`` starts ``python -m handrecon`` as a child process, for real signals. What a case
must show: its exit status, exactly one stderr line naming the problem (progress lines,
which redraw themselves on a terminal, do not count), and no output created or changed:
``Tree`` snapshots a folder (names, bytes, modes) to compare after.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from handrecon.cli import main

# A progress line of handrecon.core.progress.Progress ("label [###---] 3/12  0.4s note"),
# printed on stderr while work goes on.
PROGRESS = re.compile(r"^(detecting corners|live: board pairs collected|run|recording pairs:|"
                      r"rendering boards|rendering hand|bench)( \[[#-]+\])? \d+(/\d+)? +\d+\.\ds")
REPO = Path(__file__).resolve().parent.parent


def cli(args: list[str]) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``handrecon ARGS`` run in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def problem_lines(stderr: str) -> list[str]:
    """The stderr lines that are not progress updates."""
    return [line for line in stderr.splitlines() if line.strip() and not PROGRESS.match(line)]


def one_line(stderr: str, *words: str) -> str:
    """The single non-progress stderr line, checked to hold every one of ``words``
    (case-insensitive) and to be no traceback."""
    lines = problem_lines(stderr)
    assert len(lines) == 1, f"expected one line on stderr, got {lines}"
    line = lines[0]
    assert "Traceback" not in stderr and "internal error" not in line, stderr
    for w in words:
        assert w.lower() in line.lower(), f"{w!r} not in {line!r}"
    return line


class Tree:
    """What a folder holds (relative path -> (sha1 of the bytes, mode)), to check that a
    refused command created, changed or left behind nothing there."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.files = self._scan()

    def _scan(self) -> dict[str, tuple[str, int]]:
        out = {}
        for p in sorted(self.root.rglob("*")):
            rel = str(p.relative_to(self.root))
            if p.is_file():
                out[rel] = (hashlib.sha1(p.read_bytes()).hexdigest(), p.stat().st_mode)
            else:
                out[rel] = ("dir", p.stat().st_mode)
        return out

    def assert_unchanged(self) -> None:
        now = self._scan()
        added = sorted(set(now) - set(self.files))
        removed = sorted(set(self.files) - set(now))
        changed = sorted(k for k in set(now) & set(self.files) if now[k] != self.files[k])
        assert not (added or removed or changed), f"added {added}, removed {removed}, changed {changed}"


class Spawned:
    """``python -m handrecon ARGS`` as a child process; stderr read as it comes, so a test
    can wait for a line that says which phase the command is in before signalling it."""

    def __init__(self, args: list[str], cwd: Path | None = None, env: dict | None = None,
                 python_code: str | None = None) -> None:
        full_env = dict(os.environ, **(env or {}))
        full_env["PYTHONUNBUFFERED"] = "1"
        cmd = ([sys.executable, "-c", python_code] if python_code is not None
               else [sys.executable, "-m", "handrecon"]) + [str(a) for a in args]
        # As in a terminal, Ctrl-C's default action: a child started from a background job
        # of a script inherits SIGINT ignored, and Python then installs no handler for it.
        self.proc = subprocess.Popen(cmd, cwd=cwd, env=full_env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True,
                                     preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self._err: list[str] = []
        self._out: list[str] = []
        self._threads = [threading.Thread(target=self._pump, args=(s, buf), daemon=True)
                         for s, buf in ((self.proc.stderr, self._err), (self.proc.stdout, self._out))]
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream, buf: list[str]) -> None:
        for line in stream:
            buf.append(line)

    def wait_for(self, pattern: str, timeout: float = 120.0) -> str:
        """Block until a stderr line matches ``pattern`` (regex); return it."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            lines = list(self._err)
            for line in lines[seen:]:
                if rx.search(line):
                    return line
            seen = len(lines)
            if self.proc.poll() is not None and len(self._err) == seen:
                break
            time.sleep(0.02)
        self.kill()
        raise AssertionError(f"no stderr line matching {pattern!r}; stderr so far: {''.join(self._err)}")

    def kill(self) -> None:
        """End the child (a test that failed must not leave it running)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=30)

    def sigint(self) -> None:
        self.proc.send_signal(signal.SIGINT)

    def send(self, signum: int) -> None:
        self.proc.send_signal(signum)

    def finish(self, timeout: float = 120.0) -> tuple[int, str, str]:
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        for t in self._threads:
            t.join(timeout=10)
        return rc, "".join(self._out), "".join(self._err)


def run_args(session: Path, *flags, videos: Path | None = None, **over) -> list[str]:
    """``run`` arguments for a rendered session: its stereo.yaml, colors.yaml and hand.yaml,
    the videos beside them or in ``videos``; ``flags`` first (as given, paths made str),
    then options from ``over`` (``max_frames=3`` is ``--max-frames 3``; None leaves one out)."""
    take = session if videos is None else videos
    args = {"--left": take / "left.avi", "--right": take / "right.avi",
            "--calib": session / "stereo.yaml", "--colors": session / "colors.yaml",
            "--hand": session / "hand.yaml"}
    args.update({"--" + k.replace("_", "-"): v for k, v in over.items()})
    out = ["run", *(str(f) for f in flags)]
    for k, v in args.items():
        if v is not None:
            out += [k, str(v)]
    return out


def calibrate_and_tune(folder: Path) -> None:
    """A rendered session set up as a user does: calibrated from its boards (9x6, 25 mm)
    into ``stereo.yaml``, colours tuned with ``--auto`` on its left video into
    ``colors.yaml``, both beside it."""
    assert main(["calibrate", "--left", str(folder / "boards" / "left_*.png"), "--right",
                 str(folder / "boards" / "right_*.png"), "--board", "9x6", "--square", "25",
                 "--out", str(folder / "stereo.yaml")]) == 0
    assert main(["tune-colors", "--left", str(folder / "left.avi"), "--auto",
                 "--out", str(folder / "colors.yaml")]) == 0
