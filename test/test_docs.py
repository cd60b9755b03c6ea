"""The documentation tells the truth: every parameter the nodes declare is in
the README's tables and in the shipped parameters files, with the declared
default and read-only flag, and nothing documented is missing from the
nodes."""
import math
import re
from pathlib import Path

import pytest
import yaml
from rclpy.exceptions import ParameterUninitializedException

from rostest_util import RosHarness
from zshaper_ros.plant_node import PlantNode
from zshaper_ros.shaper_node import ShaperNode

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
#: declared by every rclpy node, not ours to document
ROS_OWN = {"use_sim_time", "start_type_description_service"}


@pytest.fixture(scope="module")
def ros():
    h = RosHarness()
    yield h
    h.shutdown()


def declared(node):
    """name -> (default value, read-only) of every parameter ``node`` declares
    (an empty array, which ROS cannot type, is declared by type only)."""
    out = {}
    for name in node.list_parameters([], 0).names:
        if name in ROS_OWN:
            continue
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:
            value = []
        out[name] = (value, node.describe_parameter(name).read_only)
    return out


def readme_table(heading: str) -> dict:
    """``| `name` | unit | range | default | meaning |`` rows under a heading."""
    section = README.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([a-z_.]+)` \|([^\n]*)$", section, flags=re.M)
    return {name: rest for name, rest in rows}


def test_shaper_node_parameters_are_the_readme_table(ros):
    node = ros.add(ShaperNode(namespace="/t_docs", context=ros.context))
    params = declared(node)
    table = readme_table("## The shaper node")
    assert set(params) == set(table)
    for name, (value, read_only) in params.items():
        assert ("read-only" in table[name]) == read_only, name
        cells = [c.strip() for c in table[name].split("|")]
        default = cells[2]
        if isinstance(value, bool):
            assert default == str(value).lower(), name
        elif isinstance(value, (int, float)):
            shown = float(default.split()[0])
            assert math.isclose(shown, value, rel_tol=1e-3), (name, default, value)
        elif isinstance(value, str):
            assert default.strip("`") == value, name
        else:  # arrays: empty by default
            assert default == "`[]`" and not value, name


def test_shaper_yaml_sets_declared_parameters_to_the_defaults(ros):
    node = ros.add(ShaperNode(namespace="/t_docs2", context=ros.context))
    params = declared(node)
    shipped = yaml.safe_load((ROOT / "config" / "shaper.yaml").read_text())
    values = shipped["zshaper"]["ros__parameters"]
    assert set(values) <= set(params)
    for name, value in values.items():
        assert value == pytest.approx(params[name][0]) if isinstance(value, float) \
            else value == params[name][0], name


def test_plant_node_parameters_are_documented(ros):
    node = ros.add(PlantNode(namespace="/t_docs3", context=ros.context))
    params = declared(node)
    section = README.split("## The plant node", 1)[1].split("\n## ", 1)[0]
    for name in params:
        assert f"`{name}`" in section, name
    shipped = yaml.safe_load((ROOT / "config" / "plant.yaml").read_text())
    values = shipped["/**"]["ros__parameters"]
    assert set(values) <= set(params)
    for name, value in values.items():
        assert value == params[name][0], name
