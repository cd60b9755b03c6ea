# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The ``zshaper identify`` command: excite a robot, measure it, identify every mode, recommend.

::

    zshaper identify --command-topic T --response-topic T [--command-type TYPE]
        [--response-type TYPE] [--channel I | --joint NAME] [--field F] [--axis x|y|z]
        [--method chirp|step] [--f-min HZ --f-max HZ] [--amplitude A] [--duration S]
        [--hold V ...] [--vtol V] [--band B] [--apply NODE] [--json] [--plot FILE.png]
        [--save FILE.csv]
    zshaper identify --from FILE.csv [...]

The excitation is :mod:`zshaper_ros.core.identify`'s, published on the node clock around the
hold position.  The response types, the time bases, the return to the hold and the exit
statuses are in doc/identify.md.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import signal
import sys
import time
from typing import Callable, Optional

import numpy as np

from . import map_point
from ..core import identify as ident
from ..ros.messages import normalize_type_name

__all__ = ['add_arguments', 'run', 'read_samples', 'write_samples', 'make_reader',
           'format_report', 'apply_parameters', 'IdentifyError']

DEFAULT_TYPE = 'std_msgs/msg/Float64MultiArray'
RESPONSE_TYPES = ('std_msgs/msg/Float64MultiArray', 'std_msgs/msg/Float64',
                  'sensor_msgs/msg/JointState', 'sensor_msgs/msg/Imu')
#: what a response field measures of a commanded position
MEASURES = {'position': 'position', 'velocity': 'velocity', 'effort': 'acceleration',
            'linear_acceleration': 'acceleration', 'angular_velocity': 'velocity',
            'data': 'position'}


class IdentifyError(Exception):
    """A failure reported as one line (exit status 1)."""


# --------------------------------------------------------------------------
# command line

def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``zshaper identify`` to ``p``."""
    t = p.add_argument_group('topics')
    t.add_argument('--command-topic', metavar='T', help='topic the excitation is published on')
    t.add_argument('--response-topic', metavar='T', help='topic the response is measured on')
    t.add_argument('--command-type', default=DEFAULT_TYPE, metavar='TYPE',
                   help='message type of the command (default: %(default)s)')
    t.add_argument('--response-type', metavar='TYPE',
                   help=f'message type of the response: one of {", ".join(RESPONSE_TYPES)} '
                   '(default: the command type)')
    t.add_argument('--channel', type=int, default=0, metavar='I',
                   help='channel excited and measured (Float64MultiArray data[I]; default 0)')
    t.add_argument('--joint', metavar='NAME', help='JointState joint excited and measured')
    t.add_argument('--field', metavar='F',
                   help='response field: position|velocity|effort (JointState, default '
                   'position), linear_acceleration|angular_velocity (Imu, default '
                   'linear_acceleration)')
    t.add_argument('--axis', choices=('x', 'y', 'z'), default='x',
                   help='Imu axis (default: %(default)s)')
    t.add_argument('--hold', type=float, nargs='+', metavar='V',
                   help='hold position, one value per command channel (default: read from '
                   'the first response)')
    t.add_argument('--use-sim-time', action='store_true',
                   help='run on /clock (a simulated plant, a bag)')
    t.add_argument('--applied-topic', metavar='T',
                   help='stamped sensor_msgs/msg/JointState of the command the plant applied '
                   '(a controller state or reference topic; plant_node: applied): the '
                   "excitation's time base, and the loop's delay and jitter")
    e = p.add_argument_group('excitation')
    e.add_argument('--method', choices=('chirp', 'step'), default=None,
                   help='chirp (transfer function) or step (free decay); default chirp (with '
                   "--from: the file's)")
    e.add_argument('--sweep', choices=('logarithmic', 'linear'), default='logarithmic',
                   help='chirp sweep (default: %(default)s)')
    e.add_argument('--f-min', type=float, default=None, metavar='HZ',
                   help='lowest frequency excited and searched (default 1)')
    e.add_argument('--f-max', type=float, default=None, metavar='HZ',
                   help='highest frequency (default 30)')
    e.add_argument('--amplitude', type=float, default=0.01,
                   help='excitation amplitude in command units (default: %(default)s)')
    e.add_argument('--duration', type=float, default=20.0, metavar='S',
                   help='excitation length in s (default: %(default)s)')
    e.add_argument('--rate-hz', type=float, default=None, metavar='HZ',
                   help='command rate (default 500)')
    e.add_argument('--settle', type=float, default=0.5, metavar='S',
                   help='hold before the excitation, s (default: %(default)s)')
    e.add_argument('--tail', type=float, default=2.0, metavar='S',
                   help='hold after it while the response rings out, s (default: %(default)s)')
    e.add_argument('--timeout', type=float, default=5.0, metavar='S',
                   help='wall time without a response before giving up, s '
                   '(default: %(default)s)')
    i = p.add_argument_group('identification and recommendation')
    i.add_argument('--max-modes', type=int, default=4, help='at most this many modes (1-4)')
    i.add_argument('--measures', choices=('auto', 'position', 'velocity', 'acceleration'),
                   default='auto', help='what the response measures of the commanded '
                   'position (default: from --field)')
    i.add_argument('--vtol', type=float, default=0.05,
                   help='target residual vibration (default: %(default)s = 5 %%)')
    i.add_argument('--keep-weak', action='store_true',
                   help='shape weakly evidenced modes too (default: reported, not shaped)')
    i.add_argument('--band', type=float, default=0.10,
                   help='frequency band per mode, +- fraction (default %(default)s; widened '
                   'to 3 sigma)')
    o = p.add_argument_group('output')
    o.add_argument('--apply', metavar='NODE', help='set the recommended parameters on this '
                   'shaper node (one SetParametersAtomically call)')
    o.add_argument('--json', action='store_true', help='print one JSON object')
    o.add_argument('--plot', metavar='FILE.png', help='draw the FRF and the recommended '
                   "shaper's sensitivity (needs matplotlib)")
    o.add_argument('--save', metavar='FILE.csv', help='write the raw samples')
    o.add_argument('--from', dest='from_file', metavar='FILE.csv',
                   help='identify from saved samples instead of exciting')
    o.add_argument('--quiet', action='store_true', help='no progress line')
    map_point.add_arguments(p)


# --------------------------------------------------------------------------
# samples on disk

def write_samples(path: str, samples: dict, meta: dict) -> None:
    """
    Write raw samples as CSV.

    Raw samples as CSV: a ``# key=value ...`` line, then rows
    ``stream,time_s,value`` (stream ``command`` or ``response``).
    """
    with open(path, 'w', newline='') as f:
        f.write('# zshaper identify samples: '
                + ' '.join(f'{k}={v}' for k, v in meta.items()) + '\n')
        w = csv.writer(f)
        w.writerow(['stream', 'time_s', 'value'])
        for stream in ('command', 'response'):
            t, x = samples[stream]
            for a, b in zip(t, x):
                w.writerow([stream, repr(float(a)), repr(float(b))])


def read_samples(path: str) -> tuple[dict, dict]:
    """
    Read the samples and metadata of a recorded file.

    ``(samples, meta)`` of a file :func:`write_samples` wrote; also reads
    a plain ``time_s,command,response`` table.  ValueError if neither.
    """
    meta: dict = {}
    cmd_t, cmd, rsp_t, rsp = [], [], [], []
    try:
        with open(path, newline='') as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise ValueError(f'cannot read {path!r}: {e.strerror or e}') from None
    rows = []
    for line in lines:
        if line.startswith('#'):
            for item in line.split(':', 1)[-1].split():
                if '=' in item:
                    k, v = item.split('=', 1)
                    meta[k] = v
        elif line.strip():
            rows.append(line)
    table = list(csv.reader(rows))
    if not table:
        raise ValueError(f'{path!r} has no samples')
    head = [h.strip() for h in table[0]]
    try:
        if head == ['stream', 'time_s', 'value']:
            for s, t, v in table[1:]:
                if s == 'command':
                    cmd_t.append(float(t))
                    cmd.append(float(v))
                elif s == 'response':
                    rsp_t.append(float(t))
                    rsp.append(float(v))
        elif head == ['time_s', 'command', 'response']:
            for t, c, r in table[1:]:
                cmd_t.append(float(t))
                cmd.append(float(c))
                rsp_t.append(float(t))
                rsp.append(float(r))
        else:
            raise ValueError
    except ValueError:
        raise ValueError(f'{path!r} is not a samples file (columns stream,time_s,value or '
                         f'time_s,command,response)') from None
    return {'command': (np.array(cmd_t), np.array(cmd)),
            'response': (np.array(rsp_t), np.array(rsp))}, meta


# --------------------------------------------------------------------------
# response readers

def make_reader(type_name: str, channel: int = 0, joint: Optional[str] = None,
                field: Optional[str] = None, axis: str = 'x'
                ) -> tuple[type, Callable, str]:
    """
    Return the message class, reader and field of a response type.

    ``(message class, read, field)``: ``read(msg)`` is ``(stamp_ns or None,
    value)``, the value NaN when the message lacks it (a missing joint,
    a short array); ValueError for an unsupported type or field.
    """
    name = normalize_type_name(type_name)
    if name == 'std_msgs/msg/Float64MultiArray':
        from std_msgs.msg import Float64MultiArray as cls
        if channel < 0:
            raise ValueError(f'--channel must be >= 0, got {channel}')

        def read(msg):
            d = msg.data
            return None, float(d[channel]) if channel < len(d) else math.nan
        return cls, read, 'data'
    if name == 'std_msgs/msg/Float64':
        from std_msgs.msg import Float64 as cls
        return cls, (lambda msg: (None, float(msg.data))), 'data'
    if name == 'sensor_msgs/msg/JointState':
        from sensor_msgs.msg import JointState as cls
        field = field or 'position'
        if field not in ('position', 'velocity', 'effort'):
            raise ValueError(f'--field for JointState is position, velocity or effort, '
                             f'got {field!r}')
        if not joint:
            raise ValueError('a JointState response needs --joint NAME')

        def read(msg):
            values = getattr(msg, field)
            try:
                i = list(msg.name).index(joint)
                v = float(values[i])
            except (ValueError, IndexError):
                v = math.nan
            return _stamp_ns(msg), v
        return cls, read, field
    if name == 'sensor_msgs/msg/Imu':
        from sensor_msgs.msg import Imu as cls
        field = field or 'linear_acceleration'
        if field not in ('linear_acceleration', 'angular_velocity'):
            raise ValueError(f'--field for Imu is linear_acceleration or angular_velocity, '
                             f'got {field!r}')

        def read(msg):
            return _stamp_ns(msg), float(getattr(getattr(msg, field), axis))
        return cls, read, field
    raise ValueError(f'--response-type must be one of {", ".join(RESPONSE_TYPES)}, '
                     f'got {type_name!r}')


def _stamp_ns(msg) -> Optional[int]:
    s = msg.header.stamp
    ns = s.sec * 1_000_000_000 + s.nanosec
    return ns if ns > 0 else None


# --------------------------------------------------------------------------
# the report

def _pm(x: float, s: float, digits: int) -> str:
    return f'{x:.{digits}f} ± {s:.{digits}f}' if math.isfinite(s) else f'{x:.{digits}f}'


def format_report(found: ident.Identification, rec: ident.Recommendation,
                  f_min: float, f_max: float) -> str:
    """Return the readable table of an identification and its recommendation."""
    n = len(found.modes)
    lines = [f'{"identified" if n else "found"} {n} mode{"s" if n != 1 else ""} from '
             f'{found.duration_s:.1f} s of {found.method} response, {f_min:g}-{f_max:g} Hz at '
             f'{found.rate_hz:g} Hz ({found.samples} samples; dropped '
             f"{found.dropped['response']} response, {found.dropped['command']} command)",
             f'coherence {found.coherence_mean:.3f} (band mean), fit {found.fit_percent:.1f} %, '
             f'delay {1e3 * found.delay_s:.2f} ms, noise {found.noise_std:.3g}']
    if found.reason:
        lines.append(f'no mode identified: {found.reason}')
    if n:
        lines.append('')
        lines.append('  mode  frequency (Hz)        omega_n (rad/s)  zeta                '
                     'coherence  evidence')
        for i, m in enumerate(found.modes, 1):
            lines.append(f'  {i:4d}  {_pm(m.frequency_hz, m.frequency_std_hz, 4):20s}  '
                         f'{m.omega_n:15.4f}  {_pm(m.zeta, m.zeta_std, 4):18s}  '
                         f'{m.coherence:9.3f}  {m.evidence:8.3g}'
                         + ('  weak: not shaped' if m.weak else ''))
    if rec.alternatives:
        lines.append('')
        bands = ', '.join(f"±{100 * b['relative']:.1f} %" for b in rec.bands)
        lines.append(f"shapers over each mode's band ({bands}) and zeta ± 3 sigma, "
                     f'target {100 * rec.vtol:g} %:')
        lines.append('  type              duration (ms)  worst residual (%)')
        for c in rec.alternatives:
            d = c.as_dict()
            mark = ' <- recommended' if rec.recommended and c.parameters == rec.recommended \
                else ''
            lines.append(f'  {d["type"]:16s}  {1e3 * c.duration_s:13.1f}  '
                         f'{100 * c.worst_residual:18.2f}{mark}')
    lines.append('')
    if rec.recommended:
        p = rec.recommended
        lines.append('recommended: ' + ' '.join(f'{k}:={_param_text(v)}' for k, v in p.items()))
    else:
        lines.append(f'recommended: nothing ({rec.reason})')
    return '\n'.join(lines) + '\n'


def _param_text(v) -> str:
    if isinstance(v, list):
        return '[' + ','.join(f'{x:.6g}' for x in v) + ']'
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def _plot(path: str, found: ident.Identification, rec: ident.Recommendation,
          f_min: float, f_max: float) -> None:
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise ValueError('--plot needs matplotlib (pip install matplotlib)') from None
    from ..core.analysis import residual_vibration
    from ..core.design import design_modes
    fig = Figure(figsize=(8, 6.5), layout='constrained')
    ax1, ax2 = fig.subplots(2, 1)
    f = found.frf.frequency_hz
    band = (f >= f_min) & (f <= f_max)
    ax1.semilogy(f[band], np.abs(found.frf.H[band]), '.', ms=3, label='measured (H1)')
    if found.modes:
        ff = np.linspace(f_min, f_max, 2000)
        ax1.semilogy(ff, np.abs(ident.model_frf(ff, {**found.model, 'tau': 0.0})),
                     label='fitted modes')
        for m in found.modes:
            ax1.axvline(m.frequency_hz, color='C3', lw=0.8, ls='--')
            ax1.annotate(f'{m.frequency_hz:.3f} Hz\nζ {m.zeta:.3f}', (m.frequency_hz, 1),
                         xycoords=('data', 'axes fraction'), va='top', fontsize=8)
    ax1.set_xlabel('frequency (Hz)')
    ax1.set_ylabel('|response / command|')
    ax1.legend(loc='lower left', fontsize=8)
    ax1.set_title('frequency response')
    p = rec.recommended
    if p:
        s = design_modes(p['shaper'], [p['omega_n']] + p['extra_omega_n'],
                         [p['zeta']] + p['extra_zeta'], vtol=p['vtol'], humps=p['humps'],
                         derivatives=p['derivatives'])
        hi = 1.5 * max(b['omega_hi'] for b in rec.bands) / (2 * np.pi)
        ff = np.linspace(0.01, hi, 2000)
        for b, m in zip(rec.bands, found.modes):
            ax2.plot(ff, 100 * residual_vibration(s.amplitudes, s.times, 2 * np.pi * ff,
                                                  m.zeta), lw=1,
                     label=f'ζ = {m.zeta:.3f}')
            ax2.axvspan(b['omega_lo'] / (2 * np.pi), b['omega_hi'] / (2 * np.pi),
                        color='C2', alpha=0.15)
        ax2.axhline(100 * rec.vtol, color='k', lw=0.8, ls=':')
        ax2.set_ylim(0, 100)
        ax2.legend(fontsize=8)
        label = rec.best.as_dict()['type'] if rec.best else p['shaper']
        ax2.set_title(f'recommended: {label}, {1e3 * s.duration:.1f} ms; bands shaded')
    else:
        ax2.set_title('nothing recommended')
    ax2.set_xlabel('frequency (Hz)')
    ax2.set_ylabel('residual vibration (%)')
    try:
        fig.savefig(path, dpi=110)
    except (OSError, ValueError) as e:
        raise ValueError(f'cannot write the picture {path!r}: {e}') from None


# --------------------------------------------------------------------------
# the ROS part

def _param_msg(name, value):
    from rclpy.parameter import Parameter
    if isinstance(value, bool):
        t = Parameter.Type.BOOL
    elif isinstance(value, int):
        t = Parameter.Type.INTEGER
    elif isinstance(value, float):
        t = Parameter.Type.DOUBLE
    elif isinstance(value, str):
        t = Parameter.Type.STRING
    else:
        value = [float(v) for v in value]
        t = Parameter.Type.DOUBLE_ARRAY
    return Parameter(name, t, value).to_parameter_msg()


def apply_parameters(node, executor, target: str, params: dict, timeout: float = 10.0):
    """
    Set ``params`` on node ``target`` in one atomic call.

    Set ``params`` on node ``target`` in one SetParametersAtomically
    call (doubles as doubles, integers as integers); returns its result.
    """
    from rcl_interfaces.srv import SetParametersAtomically
    from ..ros.ros_common import call_service
    target = target if target.startswith('/') else '/' + target
    client = node.create_client(SetParametersAtomically,
                                f"{target.rstrip('/')}/set_parameters_atomically")
    req = SetParametersAtomically.Request(
        parameters=[_param_msg(k, v) for k, v in params.items()])
    try:
        return call_service(client, req, lambda t: executor.spin_once(timeout_sec=t),
                            timeout).result
    except TimeoutError:
        raise IdentifyError(f'--apply: no answer from {target} within {timeout:g} s '
                            f'(is the shaper node running?)') from None
    finally:
        node.destroy_client(client)


class _Run:
    """The excitation node and its bookkeeping (rclpy is imported here)."""

    def __init__(self, args, offsets: np.ndarray, rate_hz: float):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions
        from ..ros.messages import MessageEncoder
        from ..ros.ros_common import reliable_qos

        self.args, self.offsets, self.rate_hz = args, offsets, rate_hz
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        overrides = [Parameter('use_sim_time', value=True)] if args.use_sim_time else []
        self.node = Node('zshaper_identify', context=self.context,
                         parameter_overrides=overrides)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.cmd_type = normalize_type_name(args.command_type)
        self.joint = args.joint
        if self.cmd_type == 'sensor_msgs/msg/JointState' and not self.joint:
            raise ValueError('a JointState command needs --joint NAME')
        self.resp_type = normalize_type_name(args.response_type or args.command_type)
        cls, self.read, _ = make_reader(self.resp_type, args.channel, args.joint, args.field,
                                        args.axis)
        self._encoder_cls = MessageEncoder
        self.encoder = None
        self.hold: Optional[np.ndarray] = None
        self.first_response: Optional[object] = None
        self.resp_t: list[float] = []
        self.resp_stamp: list[float] = []
        self.resp_arrival: list[float] = []
        self.resp_wall: list[float] = []
        self.resp_v: list[float] = []
        self.applied_t: list[float] = []
        self.applied_v: list[float] = []
        self.applied_wall: list[float] = []
        self.applied_bad = 0
        self.cmd_t: list[float] = []
        self.cmd_v: list[float] = []
        self.last_response_wall: Optional[float] = None
        self.interrupted = False
        self.pub = None
        qos = reliable_qos(100)
        self.sub = self.node.create_subscription(cls, args.response_topic, self._on_response,
                                                 qos)
        if args.applied_topic:
            from sensor_msgs.msg import JointState
            self.applied_sub = self.node.create_subscription(
                JointState, args.applied_topic, self._on_applied, reliable_qos(100))
        from ..ros.messages import make_adapter
        self.pub = self.node.create_publisher(make_adapter(self.cmd_type).msg_class,
                                              args.command_topic, reliable_qos(10))

    # -- callbacks --------------------------------------------------------
    def _now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _on_response(self, msg) -> None:
        stamp, value = self.read(msg)
        if self.first_response is None:
            self.first_response = msg
        self.resp_stamp.append(math.nan if stamp is None else stamp * 1e-9)
        self.resp_arrival.append(self._now_ns() * 1e-9)
        self.resp_wall.append(time.monotonic())
        self.resp_v.append(value)
        self.last_response_wall = time.monotonic()

    def _on_applied(self, msg) -> None:
        stamp = _stamp_ns(msg)
        names = list(msg.name)
        i = names.index(self.args.joint) if self.args.joint in names else self.args.channel
        if stamp is None or not 0 <= i < len(msg.position):
            self.applied_bad += 1
            return
        self.applied_t.append(stamp * 1e-9)
        self.applied_v.append(float(msg.position[i]))
        self.applied_wall.append(time.monotonic())

    def series(self) -> tuple[dict, dict]:
        """Return the samples on their time base, and how they were timed (see doc/identify.md)."""
        a = self.args
        period = 1.0 / self.rate_hz
        stamp = np.array(self.resp_stamp, float)
        arrival = np.array(self.resp_arrival, float)
        value = np.array(self.resp_v, float)
        timing: dict = {'period_s': period}
        if stamp.size and np.all(np.isfinite(stamp)):
            t, base = stamp, 'header stamps'
        elif a.use_sim_time:
            t, lost = ident.lockstep_times(arrival, period)
            base = 'the plant period (lockstep)'
            timing['lost_ticks'] = lost
        elif len(self.applied_t):
            t = ident.pair_stamps(self.resp_wall, self.applied_wall, self.applied_t,
                                  0.75 * period)
            paired = np.isfinite(t)
            timing['paired'] = int(paired.sum())
            if paired.sum() < 0.5 * len(t):
                # no pairs to speak of: arrival it is
                t = arrival
                timing['warning'] = (f'the answers do not pair with {a.applied_topic}: '
                                     f'timed by their arrival')
            # (an unpaired answer has no time: it is dropped and counted)
            base = f'stamps of {a.applied_topic}, paired in sequence'
        else:
            t, base = arrival, 'arrival'
        timing['response_time_base'] = base
        timing['response_jitter_s'] = ident.interval_jitter(t)
        timing['arrival_jitter_s'] = ident.interval_jitter(arrival) if not a.use_sim_time \
            else 0.0
        cmd_t, cmd_v = np.array(self.cmd_t), np.array(self.cmd_v)
        timing['command_time_base'] = 'publication'
        if len(self.applied_t) >= 2:
            timing.update({f'loop_{k}': v for k, v in ident.loop_timing(
                cmd_t, cmd_v, self.applied_t, self.applied_v).items()})
            cmd_t, cmd_v = np.array(self.applied_t), np.array(self.applied_v)
            timing['command_time_base'] = f'stamps of {a.applied_topic}'
        elif a.applied_topic:
            timing['warning'] = (f'nothing stamped on {a.applied_topic}: the excitation is '
                                 f'timed by its publication')
        return ({'command': (cmd_t, cmd_v), 'response': (t, value)}, timing)

    # -- hold position ------------------------------------------------------
    def set_hold(self) -> None:
        a = self.args
        if a.hold is not None:
            hold = np.array(a.hold, dtype=float)
        else:
            self.wait_for_response(f'a first message on {a.response_topic} (to read the hold '
                                   f'position; or give --hold)')
            hold = self._hold_from(self.first_response)
        if self.cmd_type == 'sensor_msgs/msg/JointState':
            self.encoder = self._encoder_cls(self.cmd_type, joints=[self.joint])
        elif self.cmd_type == 'std_msgs/msg/Float64MultiArray':
            self.encoder = self._encoder_cls(self.cmd_type, channels=len(hold))
        else:
            self.encoder = self._encoder_cls(self.cmd_type)
        n = self.encoder.n_channels
        ch = 0 if self.cmd_type == 'sensor_msgs/msg/JointState' else a.channel
        if len(hold) != n:
            raise ValueError(f'--hold has {len(hold)} value(s); {self.cmd_type} here has '
                             f'{n} channel(s)')
        if not 0 <= ch < n:
            raise ValueError(f'--channel {ch} is not a channel of the command (0..{n - 1})')
        self.hold, self.ch = hold, ch

    def _hold_from(self, msg) -> np.ndarray:
        if self.resp_type == self.cmd_type and self.cmd_type == 'std_msgs/msg/Float64MultiArray':
            return np.array(msg.data, dtype=float)
        _, v = self.read(msg)
        single = self.cmd_type in ('std_msgs/msg/Float64', 'sensor_msgs/msg/JointState')
        if single and (self.args.field or 'position') in ('position', 'data') \
                and math.isfinite(v):
            return np.array([v])
        raise ValueError('cannot read the hold position from this response: give --hold')

    def wait_for_response(self, what: str) -> None:
        end = time.monotonic() + self.args.timeout
        while self.first_response is None:
            if self.interrupted:
                raise KeyboardInterrupt
            if time.monotonic() > end:
                raise IdentifyError(f'no message on {self.args.response_topic} within '
                                    f"{self.args.timeout:g} s (waiting for {what.split(' (')[0]})")
            self.executor.spin_once(timeout_sec=0.02)

    # -- publishing -----------------------------------------------------------
    def publish(self, offset: float, t_ns: int) -> None:
        values = self.hold.copy()
        values[self.ch] += offset
        stamp = t_ns if self.encoder.adapter.stamped else None
        self.pub.publish(self.encoder(values, stamp))
        self.cmd_t.append(t_ns * 1e-9)
        self.cmd_v.append(float(values[self.ch]))

    def excite(self, progress: Callable[[float, int], None]) -> None:
        """
        Publish every sample at its time.

        Publish every sample at its time; raise IdentifyError on a
        response timeout, KeyboardInterrupt when interrupted (the caller
        returns the command to the hold).
        """
        a = self.args
        n = len(self.offsets)
        state = {'t0': None, 'k': -1}
        period = 1.0 / self.rate_hz

        def tick(now=None):
            now = self._now_ns() if now is None else now
            if now == 0:
                return                    # sim time before the first /clock
            if state['t0'] is None:
                state['t0'] = now
            k = min(n - 1, int(round((now - state['t0']) * 1e-9 * self.rate_hz)))
            if k > state['k']:
                state['k'] = k
                self.publish(float(self.offsets[k]), now)

        if a.use_sim_time:
            # every new /clock time is a tick: react to it at once (a timer
            # on sim time wakes up later and costs the lockstep a wait)
            from rosgraph_msgs.msg import Clock
            from ..ros.ros_common import reliable_qos
            timer = self.node.create_subscription(
                Clock, '/clock',
                lambda m: tick(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
                reliable_qos(10))
        else:
            timer = self.node.create_timer(period, tick)
        started = time.monotonic()
        last_progress = 0.0
        try:
            while state['k'] < n - 1:
                if self.interrupted:
                    raise KeyboardInterrupt
                self.executor.spin_once(timeout_sec=0.02)
                wall = time.monotonic()
                heard = self.last_response_wall or started
                if state['k'] >= 0 and wall - heard > a.timeout:
                    raise IdentifyError(
                        f'no message on {a.response_topic} for {a.timeout:g} s '
                        f'({len(self.resp_v)} received); the command was returned to its '
                        f'start')
                if state['k'] < 0 and wall - started > a.timeout:
                    raise IdentifyError(f'the clock did not move for {a.timeout:g} s'
                                        + (' (is /clock published?)' if a.use_sim_time else ''))
                if wall - last_progress >= 0.25:
                    last_progress = wall
                    progress(max(0, state['k']) / self.rate_hz, len(self.resp_v))
        finally:
            if a.use_sim_time:
                self.node.destroy_subscription(timer)
            else:
                self.node.destroy_timer(timer)

    def return_to_start(self) -> None:
        """
        Ramp from the last command back to the hold.

        Ramp from the last command back to the hold (node time, at most
        about a second of wall time), then publish the hold itself.
        """
        if self.hold is None or self.encoder is None:
            return
        last = self.cmd_v[-1] - self.hold[self.ch] if self.cmd_v else 0.0
        back = ident.ramp(last, 0.0, 0.5, self.rate_hz)
        t0, end = self._now_ns(), time.monotonic() + 1.5
        k = 0
        try:
            while k < len(back) - 1 and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.005)
                now = self._now_ns()
                j = min(len(back) - 1, int(round((now - t0) * 1e-9 * self.rate_hz)))
                if j > k:
                    k = j
                    self.publish(float(back[k]), now)
            for _ in range(3):   # the hold itself, whatever the clock did
                self.publish(0.0, self._now_ns())
                self.executor.spin_once(timeout_sec=0.01)
            # reliable: the readers have the hold before this process ends
            from rclpy.duration import Duration
            self.pub.wait_for_all_acked(Duration(seconds=1.0))
        except Exception:  # noqa: BLE001 - best effort while shutting down
            pass

    def close(self) -> None:
        from ..ros.ros_common import shutdown_context
        shutdown_context(self.executor, [self.node], self.context)


def _progress(quiet: bool, total: float) -> Callable[[float, int], None]:
    tty = sys.stderr.isatty()
    state = {'last': -10.0}

    def show(t: float, responses: int) -> None:
        if quiet:
            return
        if tty:
            sys.stderr.write(f'\rexciting {t:6.1f} / {total:.1f} s, {responses} responses ')
            sys.stderr.flush()
        elif t - state['last'] >= 5.0:
            state['last'] = t
            sys.stderr.write(f'exciting {t:6.1f} / {total:.1f} s, {responses} responses\n')
    return show


def _excitation(args, rate_hz: float, f_min: float, f_max: float) -> np.ndarray:
    if args.method in (None, 'chirp'):
        core = ident.chirp(args.duration, rate_hz, f_min, f_max, args.amplitude, args.sweep)
        tail = np.zeros(int(round(args.tail * rate_hz)))
    else:
        core = ident.step(args.duration, rate_hz, args.amplitude, rise_s=1.0 / (2.0 * f_max))
        back = ident.ramp(args.amplitude, 0.0, max(1.0, 2.0 / f_min), rate_hz)
        tail = np.concatenate((back, np.zeros(int(round(args.tail * rate_hz)))))
    lead = np.zeros(int(round(args.settle * rate_hz)))
    return np.concatenate((lead, core, tail))


def run(args) -> int:
    """Run ``zshaper identify`` with parsed ``args``; returns the exit status."""
    f_min = 1.0 if args.f_min is None else args.f_min
    f_max = 30.0 if args.f_max is None else args.f_max
    rate_hz = 500.0 if args.rate_hz is None else args.rate_hz
    if not 1 <= args.max_modes <= 4:
        raise ValueError(f'--max-modes must be in 1..4, got {args.max_modes}')
    if not 0 < args.vtol < 1:
        raise ValueError(f'--vtol must be in (0, 1), got {args.vtol}')
    if not 0 <= args.band < 1:
        raise ValueError(f'--band must be in [0, 1), got {args.band}')
    field = args.field or ('linear_acceleration' if normalize_type_name(
        args.response_type or args.command_type) == 'sensor_msgs/msg/Imu' else 'position')
    measures = MEASURES.get(field, 'position') if args.measures == 'auto' else args.measures
    method = args.method or 'chirp'
    timing: dict = {}
    if args.from_file:
        samples, meta = read_samples(args.from_file)
        timing = {'response_time_base': f'the file ({args.from_file})',
                  'response_jitter_s': ident.interval_jitter(samples['response'][0])}
        f_min = float(meta.get('f_min', f_min)) if args.f_min is None else f_min
        f_max = float(meta.get('f_max', f_max)) if args.f_max is None else f_max
        rate_hz = float(meta.get('rate_hz', rate_hz)) if args.rate_hz is None else rate_hz
        if args.method is None and meta.get('method') in ('chirp', 'step'):
            method = meta['method']
        if args.measures == 'auto' and 'measures' in meta:
            measures = meta['measures']
    else:
        if not args.command_topic or not args.response_topic:
            raise ValueError('give --command-topic and --response-topic (or --from FILE.csv)')
        if args.amplitude <= 0 or not math.isfinite(args.amplitude):
            raise ValueError(f'--amplitude must be a finite number > 0, got {args.amplitude}')
        if args.timeout <= 0:
            raise ValueError(f'--timeout must be > 0, got {args.timeout}')
        offsets = _excitation(args, rate_hz, f_min, f_max)
        samples, timing = _measure(args, offsets, rate_hz)
        _warn_timing(args, timing, f_max)
        if args.save:
            write_samples(args.save, samples, {'method': method, 'f_min': f_min,
                                               'f_max': f_max, 'rate_hz': rate_hz,
                                               'measures': measures})
    (tc, u), (tr, y) = samples['command'], samples['response']
    if len(tr) < 2:
        raise IdentifyError(f'only {len(tr)} response sample(s): nothing to identify')
    found = ident.identify(tc, u, tr, y, rate_hz=rate_hz, method=method, f_min=f_min,
                           f_max=f_max, max_modes=args.max_modes, measures=measures)
    shaped = [m for m in found.modes if args.keep_weak or not m.weak]
    rec = ident.recommend(shaped, vtol=args.vtol, band=args.band)
    out = ident.report(found, rec)
    timing.setdefault('jitter_s', timing.get('loop_jitter_s', timing.get('response_jitter_s')))
    out['timing'] = timing
    out['jitter_s'] = timing['jitter_s']
    out['weak_modes_shaped'] = bool(args.keep_weak)
    if rec.recommended is None and found.modes and not shaped:
        rec.reason = ('every mode found is weakly evidenced (see evidence); give --keep-weak to '
                      'shape them anyway')
        out['recommendation_note'] = rec.reason
    if args.plot:
        _plot(args.plot, found, rec, f_min, f_max)
    applied = None
    if args.apply and rec.recommended:
        applied = _apply(args, rec.recommended)
        out['applied'] = applied
    if args.json:
        sys.stdout.write(json.dumps(_plain(out)) + '\n')
    else:
        sys.stdout.write(format_report(found, rec, f_min, f_max))
        if args.plot:
            sys.stdout.write(f'picture written to {args.plot}\n')
        if applied is not None:
            sys.stdout.write(f'{args.apply}: ' + ('parameters set' if applied['successful']
                                                  else f"refused: {applied['reason']}") + '\n')
    sys.stdout.flush()
    if not found.identified:
        raise IdentifyError(f'no mode identified: {found.reason}')
    if args.map:
        map_point.add_to_map(args, out['modes'], IdentifyError)
    if rec.recommended is None:
        raise IdentifyError(rec.reason)
    if args.apply and not applied['successful']:
        raise IdentifyError(f"{args.apply} refused the parameters: {applied['reason']}")
    return 0


def _warn_timing(args, timing: dict, f_max: float) -> None:
    """Warn on stderr when the response's time base is too rough for the band."""
    jitter = timing.get('response_jitter_s') or 0.0
    timing['phase_error_rad'] = 2 * math.pi * f_max * jitter if math.isfinite(jitter) else None
    if timing.get('response_time_base') == 'arrival' and math.isfinite(jitter) and \
            2 * math.pi * f_max * jitter > 0.1:
        timing['warning'] = (
            f'the response is timed by its arrival, with {1e3 * jitter:.2f} ms of jitter '
            f'({2 * math.pi * f_max * jitter:.2f} rad at {f_max:g} Hz): too rough to trust; use '
            f'a stamped response type (sensor_msgs/msg/JointState) or --applied-topic')
    if timing.get('warning') and not args.quiet:
        sys.stderr.write(f"warning: {timing['warning']}\n")


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _measure(args, offsets, rate_hz) -> dict:
    r = _Run(args, offsets, rate_hz)
    stop = {'sig': None}

    def on_signal(signum, frame):
        stop['sig'] = signum
        r.interrupted = True
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            r.set_hold()
            r.excite(_progress(args.quiet, len(offsets) / rate_hz))
        except KeyboardInterrupt:
            r.return_to_start()
            raise
        except IdentifyError:
            r.return_to_start()
            raise
        finally:
            if not args.quiet and sys.stderr.isatty():
                sys.stderr.write('\n')
        r.return_to_start()
        # the last responses still in flight
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            r.executor.spin_once(timeout_sec=0.02)
        return r.series()
    finally:
        r.close()
        for s, h in old.items():
            signal.signal(s, h)


def _apply(args, params: dict) -> dict:
    """One SetParametersAtomically call from a node of its own."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from ..ros.ros_common import shutdown_context
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('zshaper_identify_apply', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        res = apply_parameters(node, ex, args.apply, params)
        return {'node': args.apply, 'successful': bool(res.successful), 'reason': res.reason}
    finally:
        shutdown_context(ex, [node], ctx)
