# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
The documentation tells the truth about the nodes' parameters.

The nodes declare exactly the parameters of their tables (:mod:`zshaper_ros.core.params`),
with the tables' defaults, types, ranges and read-only flags; the README's tables and the
shipped parameters files say the same.
"""
import math
from pathlib import Path
import re

import pytest
from rcl_interfaces.msg import ParameterType
import yaml
from zshaper_ros.core.params import PLANT, SHAPER
from zshaper_ros.ros.plant_node import PlantNode
from zshaper_ros.ros.shaper_node import ShaperNode

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / 'README.md').read_text()
#: declared by every rclpy node, not ours to document
ROS_OWN = {'use_sim_time', 'start_type_description_service'}
ROS_TYPE = {'string': ParameterType.PARAMETER_STRING, 'double': ParameterType.PARAMETER_DOUBLE,
            'integer': ParameterType.PARAMETER_INTEGER, 'bool': ParameterType.PARAMETER_BOOL,
            'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
            'string_array': ParameterType.PARAMETER_STRING_ARRAY}


def readme_table(heading: str) -> dict:
    """
    Return the rows of a README parameter table under ``heading``.

    name -> [unit, range, default, meaning] of the ``| `name` | ... |``
    rows under a heading.
    """
    section = README.split(heading, 1)[1].split('\n## ', 1)[0]
    rows = re.findall(r'^\| `([a-z_.]+)` \|([^\n]*)$', section, flags=re.M)
    return {name: [c.strip() for c in rest.split('|')][:4] for name, rest in rows}


def numbers(text: str) -> list[float]:
    """Return the two bounds of the first ``[lo, hi]`` in ``text``."""
    m = re.search(r'\[([^,\]]+), ([^\]]+)\]', text)
    return [float(m.group(1)), float(m.group(2))] if m else []


@pytest.mark.parametrize('make, table', [(ShaperNode, SHAPER), (PlantNode, PLANT)],
                         ids=['shaper', 'plant'])
def test_nodes_declare_their_table(ros, make, table):
    node = ros.add(make(namespace=f'/t_docs_{make.__name__}', context=ros.context))
    names = set(node.list_parameters([], 0).names) - ROS_OWN
    assert names == {p.name for p in table}
    for p in table:
        value = node.get_parameter(p.name).value   # every one has a value
        d = node.describe_parameter(p.name)
        assert d.type == ROS_TYPE[p.kind] and d.read_only == p.read_only, p.name
        if p.is_array:
            assert list(value) == list(p.default), p.name
        else:
            assert value == p.default and type(value) is type(p.default), p.name
        assert p.description in d.description and p.unit in d.description, p.name
        if p.limits is not None and p.kind == 'double':
            r = d.floating_point_range[0]
            assert (r.from_value, r.to_value) == tuple(map(float, p.limits)), p.name
        elif p.limits is not None and p.kind == 'integer':
            r = d.integer_range[0]
            assert (r.from_value, r.to_value) == tuple(p.limits), p.name
        for choice in p.allowed or ():
            assert choice in d.additional_constraints, p.name


@pytest.mark.parametrize('heading, table', [('## The shaper node', SHAPER),
                                            ('## The plant node', PLANT)],
                         ids=['shaper', 'plant'])
def test_readme_tables_are_the_parameter_tables(heading, table):
    rows = readme_table(heading)
    assert set(rows) == {p.name for p in table}
    for p in table:
        unit, limits, default, meaning = rows[p.name]
        assert unit.replace('·', ' ') == p.unit, p.name
        assert ('read-only' in limits) == p.read_only, p.name
        if p.limits is not None:
            assert numbers(limits) == pytest.approx(list(p.limits), rel=1e-12), (p.name, limits)
        if p.name == 'shaper':
            assert all(f'`{c}`' in limits for c in p.allowed)
        if p.kind == 'bool':
            assert default == str(p.default).lower(), p.name
        elif p.kind in ('double', 'integer'):
            assert math.isclose(float(default.split()[0]), p.default, rel_tol=1e-3), p.name
        elif p.kind == 'string':
            assert default.strip('`') == p.default, p.name
        else:  # arrays: empty by default
            assert default == '`[]`' and not p.default, p.name
        assert meaning, p.name


@pytest.mark.parametrize('path, key, table', [('shaper.yaml', 'zshaper', SHAPER),
                                              ('plant.yaml', '/**', PLANT)],
                         ids=['shaper', 'plant'])
def test_shipped_parameters_files_set_table_parameters_to_their_defaults(path, key, table):
    values = yaml.safe_load((ROOT / 'config' / path).read_text())[key]['ros__parameters']
    defaults = {p.name: p.default for p in table}
    assert set(values) <= set(defaults)
    for name, value in values.items():
        assert value == pytest.approx(defaults[name]), name
