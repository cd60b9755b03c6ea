# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The ``zshaper`` command line (doc/design.md, "Contracts").

Run in-process through ``main(argv)`` and, for the contract that users see,
as the installed executable in a subprocess.  The numbers it prints are
checked against the library and against eq. (1) evaluated here.
"""
import csv
import io
import json
import math
from pathlib import Path
import struct
import subprocess
import sys
import types

import numpy as np
import pytest
from zshaper_ros.cli import main as cli
from zshaper_ros.core.analysis import insensitivity, residual_vibration, taps_vibration
from zshaper_ros.core.design import design, design_modes
from zshaper_ros.core.params import SHAPER_DEFAULTS
from zshaper_ros.core.realize import realize
from zshaper_ros.core.report import design_report

ZSHAPER = Path(sys.executable).parent / 'zshaper'
W4 = 2 * math.pi * 4.0
EI2 = ['design', '--shaper', 'ei', '--humps', '2', '--omega-n', repr(W4)]


def run(argv, capsys):
    """main(argv) in-process: (status, stdout, stderr)."""
    status = cli.main(argv)
    out, err = capsys.readouterr()
    return status, out, err


def run_json(argv, capsys):
    status, out, err = run(argv + ['--json'], capsys)
    assert status == 0, err
    assert out.count('\n') == 1  # one JSON object on one line
    return json.loads(out)


def assert_one_line_error(status, out, err, *fragments):
    assert status == 2
    assert out == ''
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('zshaper: error: ')
    assert 'Traceback' not in err
    for f in fragments:
        assert f in lines[0], (f, lines[0])


# --------------------------------------------------------------------------
# JSON

def test_json_has_the_contract_keys_and_matches_the_library(capsys):
    rep = run_json(EI2 + ['--rate-hz', '500'], capsys)
    for key in ('amplitudes', 'times', 'duration', 'zero_frequencies_hz', 'taps',
                'shaper', 'modes', 'insensitivity', 'rate_hz', 'delay_s'):
        assert key in rep, key
    s = design('ei', W4, humps=2)
    np.testing.assert_allclose(rep['amplitudes'], s.amplitudes, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rep['times'], s.times, rtol=1e-15)
    assert rep['duration'] == pytest.approx(s.times[-1], rel=1e-15)
    assert rep['duration'] == pytest.approx(1.5 * 2 * math.pi / W4, rel=1e-12)  # 1.5 periods
    np.testing.assert_allclose(rep['zero_frequencies_hz'],
                               sorted(z.omega / (2 * math.pi) for z in s.zeros))
    assert rep['shaper'] == 'ei' and rep['rate_hz'] == 500.0
    assert rep['delay_s'] == pytest.approx(float(np.dot(s.amplitudes, s.times)))
    assert rep['insensitivity'] == pytest.approx(
        insensitivity(s.amplitudes, s.times, W4, 0.0, vtol=0.05))
    np.testing.assert_array_equal(rep['taps'], realize(s, 500).taps)
    assert rep == design_report(s, realize(s, 500))  # the one JSON of a design


def test_json_taps_are_a_valid_fir_that_cancels_the_zeros(capsys):
    rep = run_json(['design', '--shaper', 'zvd', '--frequency', '4', '--zeta', '0.1',
                    '--rate-hz', '250'], capsys)
    h = np.array(rep['taps'])
    assert h.min() >= 0 and h.sum() == pytest.approx(1.0, abs=1e-12)
    assert h[0] > 0  # first tap at t = 0
    for z in rep['zeros']:
        assert taps_vibration(h, 250, z['omega'], z['zeta']) <= 1e-9
    # the taps' own V at the mode (eq. 1 evaluated here) is nil too
    assert taps_vibration(h, 250, W4, 0.1) <= 1e-9
    assert rep['taps_duration'] == pytest.approx((len(h) - 1) / 250)


def test_frequency_is_omega_n_in_hz(capsys):
    a = run_json(['design', '--shaper', 'zv', '--omega-n', repr(W4)], capsys)
    b = run_json(['design', '--shaper', 'zv', '--frequency', '4'], capsys)
    np.testing.assert_allclose(a['times'], b['times'], rtol=1e-14)
    assert 'taps' not in a  # only with --rate-hz
    assert b['times'][1] == pytest.approx(0.125)  # half a period of 4 Hz


def test_several_modes_and_zetas(capsys):
    rep = run_json(['design', '--shaper', 'ei', '--frequency', '4', '--frequency', '10',
                    '--zeta', '0.05', '--zeta', '0.02'], capsys)
    s = design_modes('ei', [W4, 2 * math.pi * 10], [0.05, 0.02],
                     humps=SHAPER_DEFAULTS['humps'])   # the shaper node's default
    np.testing.assert_allclose(rep['amplitudes'], s.amplitudes, atol=1e-15)
    assert [m['frequency_hz'] for m in rep['modes']] == pytest.approx([4.0, 10.0])
    assert [m['zeta'] for m in rep['modes']] == pytest.approx([0.05, 0.02])
    # one zeta for all modes
    one = run_json(['design', '--shaper', 'zv', '--frequency', '4', '--frequency', '10',
                    '--zeta', '0.1'], capsys)
    assert [m['zeta'] for m in one['modes']] == pytest.approx([0.1, 0.1])
    # the product cancels both modes
    for f in (4.0, 10.0):
        assert residual_vibration(one['amplitudes'], one['times'], 2 * math.pi * f, 0.1) < 1e-12


def test_no_shaping_reports_one_impulse(capsys):
    rep = run_json(['design', '--shaper', 'none', '--frequency', '4', '--rate-hz', '100'], capsys)
    assert rep['amplitudes'] == [1.0] and rep['times'] == [0.0] and rep['taps'] == [1.0]
    assert rep['zero_frequencies_hz'] == [] and rep['insensitivity'] is None


# --------------------------------------------------------------------------
# the table

def test_table_lists_impulses_zeros_insensitivity_and_taps(capsys):
    status, out, err = run(['design', '--shaper', 'zv', '--frequency', '4',
                            '--rate-hz', '100'], capsys)
    assert status == 0 and err == ''
    assert 'time (ms)' in out
    assert '125.000' in out  # the second ZV impulse at half a period, in ms
    assert '4.0000 Hz' in out  # the zero
    assert 'I(5 %)' in out
    taps = realize(design('zv', W4), 100)
    for k, v in zip(taps.indices, taps.values):
        row = f'{k:5d}  {1e3 * k / 100:10.3f}   {v:.6f}'
        assert row in out, row


def test_table_without_rate_has_no_taps(capsys):
    status, out, _ = run(EI2, capsys)
    assert status == 0
    assert 'taps at' not in out
    assert '375.0' in out  # 1.5 periods of 4 Hz, in ms


# --------------------------------------------------------------------------
# pictures

def _png_size(path):
    data = Path(path).read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    assert data[12:16] == b'IHDR'
    return struct.unpack('>II', data[16:24])


@pytest.mark.slow        # matplotlib draws two pictures: a second or two
@pytest.mark.parametrize('extra', [[], ['--rate-hz', '100']])
def test_plot_writes_a_png(tmp_path, capsys, extra):
    pytest.importorskip('matplotlib')
    path = tmp_path / 'ei2.png'
    status, out, err = run(EI2 + extra + ['--plot', str(path)], capsys)
    assert status == 0, err
    assert path.stat().st_size > 10_000
    w, h = _png_size(path)
    assert w > 400 and h > 300
    assert str(path) in out


def test_plot_into_a_missing_directory_is_one_line(tmp_path, capsys):
    pytest.importorskip('matplotlib')
    status, out, err = run(EI2 + ['--plot', str(tmp_path / 'no' / 'such.png')], capsys)
    assert_one_line_error(status, out, err, 'cannot write the picture')


# --------------------------------------------------------------------------
# the sensitivity curve for scripts

def test_sensitivity_csv_is_eq1(capsys):
    status, out, err = run(['sensitivity', '--shaper', 'ei', '--frequency', '4',
                            '--f-min', '1', '--f-max', '7', '--points', '61',
                            '--rate-hz', '200'], capsys)
    assert status == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 61
    f = np.array([float(r['frequency_hz']) for r in rows])
    V = np.array([float(r['V']) for r in rows])
    Vt = np.array([float(r['V_taps']) for r in rows])
    np.testing.assert_allclose(f, np.linspace(1, 7, 61))
    s = design('ei', W4, humps=SHAPER_DEFAULTS['humps'])
    np.testing.assert_allclose(V, residual_vibration(s.amplitudes, s.times, 2 * math.pi * f),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(Vt, taps_vibration(realize(s, 200).taps, 200, 2 * math.pi * f),
                               rtol=1e-9, atol=1e-12)


def test_sensitivity_json(capsys):
    status, out, _ = run(['sensitivity', '--frequency', '4', '--points', '11',
                          '--format', 'json'], capsys)
    assert status == 0
    data = json.loads(out)
    assert set(data) == {'frequency_hz', 'zeta', 'V'}
    assert len(data['V']) == 11
    assert data['frequency_hz'][-1] == pytest.approx(8.0)  # default: twice the mode


# --------------------------------------------------------------------------
# errors

@pytest.mark.parametrize('argv,fragment', [
    (['design', '--frequency', '4', '--rate-hz', '9', '--shaper', 'ei', '--humps', '2'],
     'the lowest rate that works is'),
    (['design', '--omega-n', '-3'], 'omega_n'),
    (['design', '--frequency', '-1'], '--frequency (Hz) must be a finite number > 0'),
    (['design', '--omega-n', 'fast'], '--omega-n'),
    (['design', '--frequency', '4', '--zeta', '1.5'], 'zeta'),
    (['design', '--frequency', '4', '--vtol', '0'], 'vtol'),
    (['design', '--frequency', '4', '--humps', '0'], 'humps'),
    (['design', '--frequency', '4', '--rate-hz', '0'], 'rate_hz'),
    (['design', '--frequency', '4', '--frequency', '9', '--zeta', '0', '--zeta', '0',
      '--zeta', '0'], '--zeta'),
    (['design', '--frequency', '4', '--shaper', 'zz'], '--shaper'),
    (['design'], '--omega-n'),
    (['design', '--frequency', '4', '--omega-n', '3'], 'not allowed'),
    (['sensitivity', '--frequency', '4', '--points', '1'], 'points'),
    (['sensitivity', '--frequency', '4', '--f-max', '-1'], 'highest frequency'),
    ([], 'COMMAND'),
    (['fly'], 'fly'),
])
def test_errors_are_one_line_and_status_2(argv, fragment, capsys):
    assert_one_line_error(*run(argv, capsys), fragment)


def test_rate_error_names_a_rate_that_works(capsys):
    status, out, err = run(['design', '--frequency', '4', '--rate-hz', '9', '--humps', '2'],
                           capsys)
    assert_one_line_error(status, out, err, 'rate_hz 9 is too low')
    low = float(err.split('the lowest rate that works is ')[1].split(' Hz')[0])
    status, out, err = run(['design', '--frequency', '4', '--rate-hz', f'{low:g}',
                            '--humps', '2'], capsys)
    assert status == 0, err


def test_help(capsys):
    status, out, _ = run(['--help'], capsys)
    assert status == 0
    for word in ('design', 'sensitivity', 'demo'):
        assert word in out
    status, out, _ = run(['design', '--help'], capsys)
    assert status == 0
    for opt in ('--shaper', '--omega-n', '--frequency', '--zeta', '--vtol', '--humps',
                '--derivatives', '--rate-hz', '--json', '--plot'):
        assert opt in out


# --------------------------------------------------------------------------
# the demo subcommand is wired to zshaper_ros.cli.demo, loaded only when run

def test_demo_is_delegated(monkeypatch, capsys):
    seen = {}
    fake = types.ModuleType('zshaper_ros.cli.demo')
    fake.add_arguments = lambda p: p.add_argument('--steps', type=int, default=1)
    fake.run = lambda args: seen.setdefault('steps', args.steps) and 0
    monkeypatch.setitem(sys.modules, 'zshaper_ros.cli.demo', fake)
    status, _, err = run(['demo', '--steps', '7'], capsys)
    assert status == 0, err
    assert seen == {'steps': 7}
    assert_one_line_error(*run(['demo', '--bogus'], capsys), '--bogus')


def test_missing_demo_fails_cleanly(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, 'zshaper_ros.cli.demo', None)  # as if not installed
    assert_one_line_error(*run(['demo'], capsys), 'demo')


# --------------------------------------------------------------------------
# the installed executable

def test_executable_json(tmp_path):
    p = subprocess.run([str(ZSHAPER)] + EI2 + ['--rate-hz', '500', '--json'],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    s = design('ei', W4, humps=2)
    np.testing.assert_allclose(rep['amplitudes'], s.amplitudes, atol=1e-15)
    np.testing.assert_array_equal(rep['taps'], realize(s, 500).taps)


def test_executable_error_is_one_line_status_2():
    p = subprocess.run([str(ZSHAPER), 'design', '--frequency', '4', '--rate-hz', '5'],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stdout == ''
    assert len(p.stderr.splitlines()) == 1 and p.stderr.startswith('zshaper: error: rate_hz 5')
    assert 'Traceback' not in p.stderr


@pytest.mark.slow   # the quick loop has test_core_modules' stricter check of the same command
def test_design_imports_neither_rclpy_nor_matplotlib():
    code = ('import sys; from zshaper_ros.cli.main import main; '
            "rc = main(['design', '--frequency', '4', '--rate-hz', '100', '--json']); "
            "bad = [m for m in ('rclpy', 'matplotlib') if m in sys.modules]; "
            'sys.exit(10 if bad else rc)')
    p = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_design_defaults_are_the_shaper_nodes():
    """The command line's design options default to the node's parameters."""
    args = cli.build_parser().parse_args(['design', '--frequency', '4'])
    for name in ('shaper', 'vtol', 'humps', 'derivatives'):
        assert getattr(args, name) == SHAPER_DEFAULTS[name], name
