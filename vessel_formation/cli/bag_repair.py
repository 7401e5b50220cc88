"""``ros2 run vessel_formation bag_repair``: restore a bag whose writer was killed.

A killed writer (recorder, simulate, reestimate) leaves ``<bag>.partial-<pid>/<bag>/`` with an
MCAP file but no ``metadata.yaml``, and the MCAP file without its summary and footer (its last
record may be cut short). This command reads every complete message of it, record by record,
and writes a proper bag (metadata.yaml, index, summary) with every complete message: same
topics, types, log times, offered QoS and type hashes. It also copies any bag, finished or
truncated. The input is only read; the default output is the bag the writer meant to create.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from vessel_formation.bag import RepairResult, repair_bag
from vessel_formation.cli.common import run_main


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation bag_repair',
        description='Restore a bag whose writer was killed (no metadata.yaml, or an MCAP file '
                    'without its summary/footer, or cut short): write a proper rosbag2 MCAP '
                    'bag with every complete message (topic, type, log time, QoS, type hash '
                    'kept) and print the messages recovered per topic.',
        epilog='SOURCE may be a bag directory, a writer\'s <bag>.partial-<pid> directory or '
               'an .mcap file. It is never modified. Exit status 2 if nothing can be '
               'recovered or the output exists (use --force).')
    p.add_argument('source', help='the unfinished bag (directory or .mcap file)')
    p.add_argument('--out', help='output bag directory (default: for <bag>.partial-<pid>, '
                                 'the <bag> the writer meant to create; else '
                                 '<bag>_repaired)')
    p.add_argument('--force', action='store_true', help='replace an existing output bag')
    p.add_argument('--json', action='store_true', help='print the result as one JSON object')
    return p


def result_dict(result: RepairResult) -> dict[str, Any]:
    """JSON form: output, sources, per-topic type and count, completeness, problems."""
    return {'out': str(result.out), 'sources': [str(s) for s in result.sources],
            'complete': result.complete, 'messages': result.messages,
            'topics': {name: {'type': t, 'messages': n}
                       for name, (t, n) in result.topics.items()},
            'problems': result.problems, 'dropped': result.dropped}


def format_result(result: RepairResult) -> str:
    """Human-readable summary: what was read, where it stopped, messages per topic."""
    lines = [f"read {', '.join(str(s) for s in result.sources)}: "
             + ('complete (nothing was lost)' if result.complete else 'unfinished')]
    lines += [f'  {p}' for p in result.problems]
    lines += [f'  dropped {n} message(s): {why}' for why, n in result.dropped.items()]
    lines.append(f'wrote {result.out}: {result.messages} messages on {len(result.topics)} '
                 'topics')
    width = max((len(t) for t in result.topics), default=5)
    lines.append(f"  {'topic':<{width}}  {'type':<34}{'messages':>9}")
    for name, (msgtype, count) in result.topics.items():
        lines.append(f'  {name:<{width}}  {msgtype:<34}{count:>9}')
    return '\n'.join(lines)


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    result = repair_bag(args.source, args.out, force=args.force)
    if args.json:
        json.dump(result_dict(result), sys.stdout)
        sys.stdout.write('\n')
    else:
        print(format_result(result))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
