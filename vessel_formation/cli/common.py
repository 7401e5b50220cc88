"""Shared plumbing of the command-line tools: ROS argument stripping, errors, progress."""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from vessel_formation.errors import VesselFormationError

EXIT_USAGE = 2      # bad input: scenario, bag, gains, arguments
EXIT_INTERRUPTED = 130


def strip_ros_args(argv: Sequence[str]) -> list[str]:
    """Drop ``--ros-args ... [--]`` blocks, which ``ros2 run`` users may append out of habit."""
    out: list[str] = []
    inside = False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
        elif inside and arg == '--':
            inside = False
        elif not inside:
            out.append(arg)
    return out


def parse_params(items: Sequence[str], parser: argparse.ArgumentParser) -> dict[str, Any]:
    """``k=v`` pairs (``--param ke2=50``) with YAML-typed values (numbers, booleans)."""
    import yaml

    params: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition('=')
        if not sep or not key:
            parser.error(f'--param expects NAME=VALUE, got {item!r}')
        params[key] = yaml.safe_load(value)
    return params


def print_result(result: Any, text: str, *, as_json: bool) -> None:
    """A command's result on stdout: one JSON object with ``--json``, else the text."""
    if as_json:
        json.dump(result, sys.stdout, default=float)
        sys.stdout.write('\n')
    else:
        print(text)


def run_main(body: Callable[[list[str]], int], argv: Sequence[str] | None) -> int:
    """Run a CLI body with the project's error conventions; returns the exit status."""
    args = strip_ros_args(sys.argv[1:] if argv is None else argv)
    try:
        return body(args)
    except VesselFormationError as err:
        print(f'error: {err}', file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED


class Progress:
    """Progress on stderr as a ``(done, total)`` callback.

    On a terminal: a tqdm bar with rate and estimated time left. Otherwise (CI logs, pipes) no
    bar, but one line per tenth of the work with the elapsed time and the estimated time left,
    so a long run still shows it is alive. ``quiet`` turns both off.
    """

    def __init__(self, label: str, *, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._bar: Any = None
        self._last_decile = -1
        self._t0 = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        if self.quiet or total <= 0:
            return
        done = min(done, total)
        if self.tty:
            self._tick_bar(done, total)
            return
        frac = done / total
        decile = int(10 * frac)
        if decile != self._last_decile:
            self._last_decile = decile
            elapsed = time.perf_counter() - self._t0
            left = f', about {elapsed * (1 - frac) / frac:.0f} s left' if 0 < frac < 1 else ''
            self.stream.write(f'{self.label}: {100 * frac:3.0f}% ({elapsed:.1f} s{left})\n')
            self.stream.flush()

    def _tick_bar(self, done: int, total: int) -> None:
        from tqdm import tqdm

        if self._bar is None:
            self._bar = tqdm(total=total, desc=self.label, file=self.stream, leave=True,
                             dynamic_ncols=True)
        self._bar.total = total
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()
