# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The ``zshaper`` command line: see a shaper before you fly it.

::

    zshaper design --shaper ei --humps 2 --omega-n 25.13 [--zeta 0] [--vtol 0.05]
                   [--rate-hz 500] [--derivatives N] [--json] [--plot FILE.png]
    zshaper sensitivity (the same design options) [--f-min HZ] [--f-max HZ]
                   [--points N] [--format csv|json]
    zshaper demo ...
    zshaper identify --command-topic T --response-topic T ... (see its --help)

Errors are one line on stderr (``zshaper: error: ...``) and exit status 2; the
defaults are the shaper node's.  doc/design.md ("Contracts") has the options
and the JSON.  Nothing here imports rclpy, except ``zshaper demo``
and ``zshaper identify``, which load their modules when run.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import sys

from ..core.design import check_positive_finite, design, design_modes, Shaper, SHAPER_NAMES
from ..core.limits import ZETA
from ..core.params import SHAPER_DEFAULTS as NODE
from ..core.realize import realize, Taps
from ..core.report import design_report, sensitivity_curve

__all__ = ['main', 'build_parser', 'shaper_from_args', 'format_table']

PROG = 'zshaper'


class UsageError(Exception):
    """A bad command line (reported as one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, but errors raise :class:`UsageError` instead of printing usage."""

    def error(self, message):
        raise UsageError(message)


# --------------------------------------------------------------------------
# the parser

def _add_design_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group('design')
    g.add_argument('--shaper', choices=SHAPER_NAMES, default=NODE['shaper'],
                   help='shaper type (default: %(default)s)')
    modes = g.add_mutually_exclusive_group(required=True)
    modes.add_argument('--omega-n', type=float, action='append', metavar='RAD_S',
                       help='natural frequency in rad/s; repeat for several modes')
    modes.add_argument('--frequency', type=float, action='append', metavar='HZ',
                       help='natural frequency in Hz, instead of --omega-n; repeat for several')
    g.add_argument('--zeta', type=float, action='append', metavar='ZETA',
                   help=f'damping ratio in [{ZETA[0]:g}, {ZETA[1]:g}]: once for all modes '
                        f"or once per mode (default: {NODE['zeta']:g})")
    g.add_argument('--vtol', type=float, default=NODE['vtol'],
                   help='vibration tolerance V, a fraction (default: %(default)s)')
    g.add_argument('--humps', type=int, default=NODE['humps'],
                   help='EI hump count (default: %(default)s)')
    g.add_argument('--derivatives', type=int, default=NODE['derivatives'], metavar='N',
                   help='ZVD order: 1 ZVD, 2 ZVDD, ... (default: %(default)s)')
    g.add_argument('--rate-hz', type=float, metavar='HZ',
                   help='controller rate: also realize the shaper as FIR taps at this rate')


def build_parser() -> argparse.ArgumentParser:
    """Make the ``zshaper`` argument parser (subcommands design, sensitivity, demo)."""
    top = _Parser(prog=PROG, description='Robust input shapers designed in the z-domain: '
                  'impulses, controller-rate taps and sensitivity curves.',
                  epilog='Try: zshaper design --shaper ei --humps 2 --frequency 4 --rate-hz 500')
    sub = top.add_subparsers(dest='command', metavar='COMMAND', parser_class=_Parser)
    sub.required = True

    d = sub.add_parser('design', help='design a shaper and print it (table, JSON, picture)',
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description='Design a shaper and print its impulses (times in ms),\n'
                       'duration, zeros (Hz), insensitivity I(V) and, given a controller\n'
                       'rate, its FIR taps (index and time of every nonzero tap).',
                       epilog='examples:\n'
                       '  zshaper design --shaper ei --humps 2 --omega-n 25.13 --rate-hz 500\n'
                       '  zshaper design --shaper zvd --frequency 4 --zeta 0.1 --json\n'
                       '  zshaper design --frequency 4 --frequency 10.5 --zeta 0.02 '
                       '--plot ei.png')
    _add_design_options(d)
    o = d.add_argument_group('output')
    o.add_argument('--json', action='store_true', help='print one JSON object instead of a table')
    o.add_argument('--plot', metavar='FILE.png',
                   help='also draw the sensitivity curve to this file (needs matplotlib)')
    d.set_defaults(handler=_cmd_design)

    s = sub.add_parser('sensitivity', help='print the sensitivity curve (CSV or JSON)',
                       description='Print the sensitivity curve V(f) of a design (and of its '
                       'taps with --rate-hz) for scripts: columns frequency_hz, zeta, V '
                       '[, V_taps]; V is a fraction, each point uses the damping ratio of '
                       'the nearest mode.')
    _add_design_options(s)
    c = s.add_argument_group('curve')
    c.add_argument('--f-min', type=float, default=0.0, metavar='HZ',
                   help='lowest frequency in Hz (default: %(default)s)')
    c.add_argument('--f-max', type=float, metavar='HZ',
                   help='highest frequency in Hz (default: twice the highest mode)')
    c.add_argument('--points', type=int, default=401,
                   help='number of points (default: %(default)s)')
    c.add_argument('--format', choices=('csv', 'json'), default='csv',
                   help='output format (default: %(default)s)')
    s.set_defaults(handler=_cmd_sensitivity)

    m = sub.add_parser('demo', add_help=False, help='run the shaper and the simulated plant '
                       "end to end (ROS 2); 'zshaper demo --help' for its options")
    m.add_argument('demo_args', nargs=argparse.REMAINDER)  # main() hands them to the demo
    m.set_defaults(handler=lambda args, out: _cmd_demo(args.demo_args))

    i = sub.add_parser('identify', add_help=False, help='excite the robot over ROS 2, identify '
                       "every mode and recommend (or --apply) a shaper; 'zshaper identify "
                       "--help' for its options")
    i.add_argument('identify_args', nargs=argparse.REMAINDER)
    i.set_defaults(handler=lambda args, out: _cmd_identify(args.identify_args))
    return top


# --------------------------------------------------------------------------
# from arguments to a design

def shaper_from_args(args) -> Shaper:
    """Make the shaper the design options ask for (ValueError naming a bad one)."""
    if args.omega_n:
        omegas = list(args.omega_n)
    else:
        omegas = [2.0 * math.pi * check_positive_finite('--frequency (Hz)', f)
                  for f in args.frequency]
    zetas = list(args.zeta) if args.zeta else [NODE['zeta']]
    if len(zetas) == 1:
        zetas = zetas * len(omegas)
    elif len(zetas) != len(omegas):
        raise ValueError(f'--zeta must be given once for all modes or once per mode '
                         f'({len(omegas)} modes, {len(zetas)} values)')
    options = {'vtol': args.vtol, 'humps': args.humps, 'derivatives': args.derivatives}
    if len(omegas) == 1:
        return design(args.shaper, omegas[0], zetas[0], **options)
    return design_modes(args.shaper, omegas, zetas, **options)


def _design_and_taps(args) -> tuple[Shaper, Taps | None]:
    shaper = shaper_from_args(args)
    taps = realize(shaper, args.rate_hz) if args.rate_hz is not None else None
    return shaper, taps


# --------------------------------------------------------------------------
# the table

def _ms(t: float) -> str:
    return f'{1e3 * t:10.3f}'


def format_table(report: dict) -> str:
    """Format a :func:`~zshaper_ros.core.report.design_report` for reading."""
    lines = []
    spec = report['spec']
    name = report['shaper']
    humps = spec.get('humps', 1)
    detail = {'ei': f"{humps} hump{'s' if humps != 1 else ''}, V = {100 * report['vtol']:g} %",
              'zvd': f"derivatives {spec.get('derivatives', 1)}"}.get(name, '')
    lines.append(f'shaper      {name}' + (f' ({detail})' if detail else '')
                 + f", {report['method']}")
    for m in report['modes']:
        lines.append(f"mode        {m['frequency_hz']:.4f} Hz ({m['omega_n']:.4f} rad/s), "
                     f"zeta {m['zeta']:g}")
    lines.append('')
    lines.append(f"impulses    {len(report['amplitudes'])}")
    lines.append('     #   time (ms)   amplitude')
    for i, (t, a) in enumerate(zip(report['times'], report['amplitudes'])):
        lines.append(f'  {i:4d}  {_ms(t)}   {a:.6f}')
    lines.append(f"duration    {1e3 * report['duration']:.3f} ms "
                 f"(mean delay {1e3 * report['delay_s']:.3f} ms)")
    if report['zero_frequencies_hz']:
        lines.append('zeros       ' + ', '.join(f'{f:.4f}' for f in report['zero_frequencies_hz'])
                     + ' Hz')
    if report['insensitivity'] is not None:
        per_mode = ', '.join(f"{m['insensitivity']:.4f}" for m in report['modes'])
        lines.append(f"I({100 * report['vtol']:g} %)     {per_mode}"
                     '  (band where V <= tolerance, fraction of omega_n)')
    if 'taps' in report:
        idx, val = report['tap_indices'], report['tap_values']
        rate = report['rate_hz']
        lines.append('')
        lines.append(f"taps at {rate:g} Hz: {len(idx)} nonzero of {len(report['taps'])}, "
                     f"duration {1e3 * report['taps_duration']:.3f} ms, residual at the zeros "
                     f"{report['taps_residual']:.1e}")
        lines.append('  index   time (ms)   tap')
        for k, v in zip(idx, val):
            lines.append(f'  {k:5d}  {_ms(k / rate)}   {v:.6f}')
    return '\n'.join(lines) + '\n'


# --------------------------------------------------------------------------
# the commands

def _cmd_design(args, out) -> int:
    shaper, taps = _design_and_taps(args)
    report = design_report(shaper, taps)
    if args.plot:
        _plot(shaper, taps, args.plot)
    if args.json:
        out.write(json.dumps(report) + '\n')
    else:
        out.write(format_table(report))
        if args.plot:
            out.write(f'\nsensitivity curve written to {args.plot}\n')
    return 0


def _plot(shaper, taps, path) -> None:
    try:
        from .plotting import plot_sensitivity
        import matplotlib  # noqa: F401  (the optional extra)
    except ImportError:
        raise UsageError("--plot needs matplotlib (install the 'plot' extra: "
                         'pip install matplotlib)') from None
    try:
        plot_sensitivity(shaper, path, taps)
    except (OSError, ValueError) as e:
        raise UsageError(f'cannot write the picture {path!r}: {e}') from None


def _cmd_sensitivity(args, out) -> int:
    shaper, taps = _design_and_taps(args)
    curve = sensitivity_curve(shaper, taps, args.f_min, args.f_max, args.points)
    if args.format == 'json':
        out.write(json.dumps({k: v.tolist() for k, v in curve.items()}) + '\n')
        return 0
    cols = list(curve)
    out.write(','.join(cols) + '\n')
    for row in zip(*(curve[c] for c in cols)):
        out.write(','.join(f'{x:.10g}' for x in row) + '\n')
    return 0


def _cmd_demo(argv) -> int:
    try:
        demo = importlib.import_module(f'{__package__}.demo')
    except ModuleNotFoundError as e:
        if e.name == f'{__package__}.demo':
            raise UsageError('the demo is not available in this installation '
                             '(zshaper_ros.cli.demo is missing)') from None
        raise UsageError(f'the demo needs {e.name!r}, which is not installed') from None
    p = _Parser(prog=f'{PROG} demo', description='Run the shaper and the simulated plant '
                'end to end.')
    demo.add_arguments(p)
    return int(demo.run(p.parse_args(argv)) or 0)


def _cmd_identify(argv) -> int:
    """
    Run ``zshaper identify`` (:mod:`zshaper_ros.cli.identify`).

    Failures are one line, exit status 1 (2 for a bad command line, 130
    interrupted).
    """
    from . import identify as identify_cli
    p = _Parser(prog=f'{PROG} identify', description='Excite a robot over ROS 2 (chirp or '
                'step), measure its response, identify every mode (frequency and damping '
                'with their uncertainty) and recommend the shortest shaper that keeps the '
                "residual vibration within --vtol over each mode's band.",
                epilog='example (the simulated plant, in simulation mode):\n'
                '  zshaper identify --command-topic /command --response-topic /payload '
                '--hold 0 --use-sim-time --apply /zshaper',
                formatter_class=argparse.RawDescriptionHelpFormatter)
    identify_cli.add_arguments(p)
    args = p.parse_args(argv)
    try:
        return identify_cli.run(args)
    except identify_cli.IdentifyError as e:
        print(f"{PROG} identify: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'{PROG} identify: interrupted; the command was returned to its start',
              file=sys.stderr)
        return 130
    except (UsageError, ValueError):
        raise
    except Exception as e:  # noqa: BLE001 - one line, never a traceback
        print(f"{PROG} identify: {type(e).__name__}: {' '.join(str(e).split())}",
              file=sys.stderr)
        return 1


def main(argv=None) -> int:
    """
    Run ``zshaper`` with ``argv`` and return the exit status.

    ``argv`` defaults to the process arguments; the status is 0, or 2 after a
    one-line error on stderr.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv[:1] == ['demo']:  # everything after it is the demo's own
            return _cmd_demo(argv[1:])
        if argv[:1] == ['identify']:
            return _cmd_identify(argv[1:])
        args = build_parser().parse_args(argv)
        return args.handler(args, sys.stdout)
    except SystemExit as e:  # --help, or a subcommand that exits
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except (UsageError, ValueError) as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
