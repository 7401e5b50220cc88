"""``ros2 run vessel_formation generate``: write an N-vessel scenario file.

The scenario is built by :mod:`vessel_formation.generators` and validated exactly as a
hand-written scenario file before anything is written; the file's header names the command
that reproduces it byte for byte.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from vessel_formation.cli.common import run_main
from vessel_formation.errors import ConfigError
from vessel_formation.generators import (
    OPTION_FLAGS,
    DisturbanceKind,
    GeneratorSpec,
    Shape,
    Topology,
    Weights,
    edge_count,
    generate_config,
    generate_yaml,
)
from vessel_formation.models import PRESETS

DEFAULTS = GeneratorSpec(n=1)


def _pair(text: str) -> tuple[float, float]:
    parts = text.split(',')
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f'expected two numbers A,B (got {text!r})')
    try:
        return float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected two numbers A,B (got {text!r})') from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(',') if x.strip())


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='ros2 run vessel_formation generate',
        description='Write an N-vessel formation scenario (an ordinary scenario file for '
                    'simulate, run_formation.sh and the nodes). vessel_1 is the leader, at '
                    'the formation centre; the undirected topology becomes directed edges '
                    'both ways except into the leader. Deterministic: the same options give '
                    'the same file.',
        epilog='example: ros2 run vessel_formation generate --n 12 --topology ring '
               '--shape circle --spacing 15 --out n12_ring_circle.yaml',
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--n', type=int, required=True, help='number of vessels (>= 1)')
    p.add_argument('--topology', choices=[t.value for t in Topology], default=DEFAULTS.topology,
                   help='undirected communication graph among the vessels (random: seeded, '
                        'connected)')
    p.add_argument('--shape', choices=[s.value for s in Shape], default=DEFAULTS.shape,
                   help='formation shape (line = line abreast)')
    p.add_argument('--spacing', type=float, default=DEFAULTS.spacing_m, metavar='M',
                   help='least distance between slots [m]')
    p.add_argument('--weights', choices=[w.value for w in Weights], default=DEFAULTS.weights,
                   help='edge weights a_ij: all 1, or seeded uniform in --weight-range')
    p.add_argument('--weight-range', type=_pair, default=DEFAULTS.weight_range,
                   metavar='LO,HI', help='range of random weights')
    p.add_argument('--edge-probability', type=float, default=DEFAULTS.edge_probability,
                   metavar='P', help='random topology: chance of each edge beyond the '
                                     'spanning tree')
    p.add_argument('--seed', type=int, default=DEFAULTS.seed,
                   help='seed of every random choice (graph, weights, jitter, disturbances)')
    p.add_argument('--leader-model', choices=sorted(PRESETS), default=DEFAULTS.leader_model,
                   help="the leader's model preset")
    p.add_argument('--follower-models', type=_names, default=DEFAULTS.follower_models,
                   metavar='LIST', help='followers\' presets: names cycled over the '
                                        'followers (a,b) or counts adding up to n-1 (a:8,b:3)'
                                        f'; presets: {", ".join(sorted(PRESETS))}')
    p.add_argument('--disturbance', choices=[d.value for d in DisturbanceKind],
                   default=DEFAULTS.disturbance,
                   help='per-vessel disturbance family (seeded; body frame)')
    p.add_argument('--observer', metavar='NAME', default=DEFAULTS.observer,
                   help='observer of every vessel')
    p.add_argument('--duration', type=float, default=DEFAULTS.duration_s, metavar='S',
                   help='simulated time [s]')
    p.add_argument('--rate', type=float, default=DEFAULTS.rate_hz, metavar='HZ',
                   help='sample rate of every node [Hz]')
    p.add_argument('--speed', type=float, default=DEFAULTS.speed_m_s, metavar='M_S',
                   help='speed of the formation centre along the reference line [m/s]')
    p.add_argument('--course', type=float, default=DEFAULTS.course_deg, metavar='DEG',
                   help='course of the reference line [deg from the x axis]')
    p.add_argument('--start', type=_pair, default=DEFAULTS.start_m, metavar='X,Y',
                   help='start of the reference line [m]')
    p.add_argument('--jitter', type=float, default=DEFAULTS.jitter_m, metavar='M',
                   help='initial position jitter around the slot, per axis [m]')
    p.add_argument('--jitter-deg', type=float, default=DEFAULTS.jitter_deg, metavar='DEG',
                   help='initial heading jitter around the course [deg]')
    p.add_argument('--name', default='', help='scenario name (default nN_TOPOLOGY_SHAPE)')
    p.add_argument('--out', type=Path, required=True, help="scenario file to write ('-': "
                                                           'standard output)')
    p.add_argument('--force', action='store_true', help='replace an existing file')
    return p


def spec_from_args(args: argparse.Namespace) -> GeneratorSpec:
    """The generator spec of parsed command-line options."""
    return GeneratorSpec(
        n=args.n, topology=args.topology, shape=args.shape, spacing_m=args.spacing,
        weights=args.weights, weight_range=tuple(args.weight_range),
        edge_probability=args.edge_probability, seed=args.seed,
        leader_model=args.leader_model, follower_models=tuple(args.follower_models),
        disturbance=args.disturbance, observer=args.observer, duration_s=args.duration,
        rate_hz=args.rate, speed_m_s=args.speed, course_deg=args.course,
        start_m=tuple(args.start), jitter_m=args.jitter, jitter_deg=args.jitter_deg,
        name=args.name)


def write_text(out: Path, text: str, *, force: bool) -> None:
    """Write atomically (temp file + rename); refuse to replace a file unless ``force``."""
    if out.exists() and not force:
        raise ConfigError('--out', 'exists already (use --force to replace it)',
                          value=str(out))
    if out.exists() and not out.is_file():
        raise ConfigError('--out', 'is not a regular file', value=str(out))
    parent = out.parent if str(out.parent) else Path('.')
    if not parent.is_dir():
        raise ConfigError('--out', 'its directory does not exist', value=str(out))
    fd, tmp = tempfile.mkstemp(dir=parent, prefix=f'.{out.name}.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as fh:
            fh.write(text)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    spec = spec_from_args(args)
    try:
        cfg = generate_config(spec)
    except ConfigError as err:          # name the option, not the spec field
        field = err.field.split('[')[0]
        if field not in OPTION_FLAGS:
            raise
        raise ConfigError(err.field.replace(field, OPTION_FLAGS[field], 1), err.problem,
                          **({'value': err.value} if err.value is not None else {})) from err
    text = generate_yaml(spec, cfg)
    if str(args.out) == '-':
        sys.stdout.write(text)
        return 0
    write_text(args.out, text, force=args.force)
    print(f'wrote {args.out}: {spec.n} vessels, {spec.topology} graph with '
          f'{edge_count(cfg)} directed edges, {spec.shape} formation', file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(_main, argv)


if __name__ == '__main__':
    sys.exit(main())
