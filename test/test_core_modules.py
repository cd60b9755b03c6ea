# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The layers: the core, the ROS shell and the command line import only what they may.

The pure core imports no ROS package and no matplotlib, the ROS shell imports no command
line, no module imports another in a cycle (imports inside functions counted), and the
core's docstring examples run (doctest).
"""
import ast
import doctest
import importlib
import json
import pathlib
import pkgutil
import subprocess
import sys

import pytest
import zshaper_ros
import zshaper_ros.core

PACKAGE = pathlib.Path(zshaper_ros.__file__).parent
CORE_MODULES = sorted(m.name for m in pkgutil.iter_modules(zshaper_ros.core.__path__))
#: the public functions of these carry examples (numpydoc "Examples")
DOCUMENTED = {'design', 'analysis', 'realize', 'damped_ei'}
#: what a fresh interpreter must not load for the core: every ROS package
#: (ROS 2's Python packages and every interface package) and matplotlib
ROS_PREFIXES = ('rclpy', 'rcl', 'rmw', 'rosidl', 'rpyutils', 'ament', 'builtin_interfaces',
                'unique_identifier_msgs', 'type_description_interfaces',
                'service_msgs', 'action_msgs', 'lifecycle_msgs')
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces')


def is_forbidden(top: str) -> bool:
    return (top == 'matplotlib' or top.startswith(ROS_PREFIXES)
            or top.endswith(ROS_SUFFIXES))


def forbidden_loaded_after(code: str) -> list:
    """Forbidden top-level packages a fresh interpreter has loaded after ``code``."""
    probe = (code + '\nimport json, sys\n'
             'print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))')
    res = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    return [m for m in json.loads(res.stdout.strip().splitlines()[-1]) if is_forbidden(m)]


def module_imports() -> dict:
    """
    Map each module of the package to the package modules it imports.

    Each module of the package (dotted name) -> the package modules it imports,
    at any depth of its code.
    """
    graph = {}
    for path in PACKAGE.rglob('*.py'):
        rel = path.relative_to(PACKAGE.parent).with_suffix('')
        name = '.'.join(rel.parts[:-1] if rel.name == '__init__' else rel.parts)
        package = name if rel.name == '__init__' else name.rpartition('.')[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names if a.name.startswith('zshaper_ros')}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split('.')
                    base = base[:len(base) - node.level + 1]
                    mod = '.'.join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ''
                if not mod.startswith('zshaper_ros'):
                    continue
                for alias in node.names:
                    sub = f'{mod}.{alias.name}'
                    has_sub = (PACKAGE.parent / (sub.replace('.', '/') + '.py')).exists()
                    targets.add(sub if has_sub else mod)
        graph[name] = targets - {name}
    return graph


def test_every_core_module_is_found():
    assert DOCUMENTED <= set(CORE_MODULES)
    assert {'shaper_node', 'plant_node', 'messages'} <= {
        m.name for m in pkgutil.iter_modules([str(PACKAGE / 'ros')])}


def test_core_modules_import_no_ros_and_no_matplotlib():
    # every core module in one fresh interpreter; one each only to name the culprits
    bad = forbidden_loaded_after('\n'.join(f'import zshaper_ros.core.{n}' for n in CORE_MODULES))
    if bad:
        culprits = {n: found for n in CORE_MODULES
                    if (found := forbidden_loaded_after(f'import zshaper_ros.core.{n}'))}
        pytest.fail(f'the core loads {bad}: {culprits}')


@pytest.mark.slow
def test_the_import_check_sees_a_ros_message_package():
    found = forbidden_loaded_after('import zshaper_ros.core.plan\nimport std_msgs.msg')
    assert 'std_msgs' in found


def test_core_modules_import_nothing_from_the_shell():
    graph = module_imports()
    for name, targets in graph.items():
        if name.startswith('zshaper_ros.core'):
            assert all(t.startswith('zshaper_ros.core') or t == 'zshaper_ros'
                       for t in targets), (name, targets)
        if name.startswith('zshaper_ros.ros'):
            assert not any(t.startswith('zshaper_ros.cli') for t in targets), (name, targets)


def test_no_import_cycles():
    graph = module_imports()
    state = {}

    def visit(node, path):
        state[node] = 'open'
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 'open':
                cycle = path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt]
                pytest.fail('import cycle: ' + ' -> '.join(cycle))
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 'done'

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_the_design_command_runs_without_ros():
    """
    Run ``zshaper design`` and ``sensitivity`` with neither ROS nor matplotlib.

    ``zshaper design`` and ``sensitivity`` need neither ROS nor matplotlib
    (only ``demo`` and ``--plot`` load them).
    """
    code = ('import contextlib, io\nfrom zshaper_ros.cli.main import main\n'
            'with contextlib.redirect_stdout(io.StringIO()):\n'
            "    assert main(['design', '--shaper', 'ei', '--humps', '2', '--frequency', '4',"
            " '--zeta', '0.05', '--rate-hz', '500', '--json']) == 0\n"
            "    assert main(['sensitivity', '--shaper', 'zvd', '--frequency', '4']) == 0\n")
    assert forbidden_loaded_after(code) == []


@pytest.mark.parametrize('name', [f'core.{m}' for m in CORE_MODULES] + ['ros.loopback'])
def test_docstring_examples_run(name):
    module = importlib.import_module(f'zshaper_ros.{name}')
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             report=True, verbose=False)
    assert result.failed == 0, f'{result.failed} docstring example(s) of {name} failed'
    if name.partition('.')[2] in DOCUMENTED or name == 'ros.loopback':
        assert result.attempted > 0


@pytest.mark.parametrize('qualname', [
    'design.design', 'design.design_modes', 'realize.realize',
    'analysis.residual_vibration', 'analysis.taps_vibration', 'analysis.sensitivity',
    'analysis.insensitivity', 'analysis.insensitivity_band',
])
def test_public_functions_have_numpydoc_sections(qualname):
    module, name = qualname.split('.')
    doc = getattr(importlib.import_module(f'zshaper_ros.core.{module}'), name).__doc__
    for section in ('Parameters', 'Returns', 'Examples'):
        assert f'\n    {section}\n    {"-" * len(section)}\n' in doc, (qualname, section)
    assert '>>> ' in doc
