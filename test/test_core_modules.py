"""The pure core: every module but the ROS shell imports neither rclpy nor
matplotlib (matplotlib only inside the functions that draw), and the examples
in its docstrings run as written (doctest)."""
import doctest
import importlib
import json
import pkgutil
import subprocess
import sys

import pytest

import zshaper_ros

#: the thin ROS shell: nodes, message adapters, their helpers, the harness
#: and the demo that drives them; every other module is core
ROS_MODULES = {"shaper_node", "plant_node", "messages", "ros_common", "harness", "demo",
               "demo_schedule", "demo_trajectory"}
MODULES = sorted(m.name for m in pkgutil.iter_modules(zshaper_ros.__path__))
CORE_MODULES = [m for m in MODULES if m not in ROS_MODULES]
#: the public functions of these carry examples (numpydoc "Examples")
DOCUMENTED = {"design", "analysis", "realize", "damped_ei", "loopback"}
FORBIDDEN = ("rclpy", "matplotlib")


def imported_after(code: str) -> list:
    """Top-level packages among FORBIDDEN that a fresh interpreter has loaded
    after running ``code``."""
    probe = (code + "\nimport json, sys\nprint(json.dumps(sorted({m.split('.')[0] for m in "
             f"sys.modules}} & set({list(FORBIDDEN)!r}))))")
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_the_split_is_what_the_package_holds():
    assert ROS_MODULES <= set(MODULES)
    assert DOCUMENTED <= set(CORE_MODULES)


@pytest.mark.parametrize("name", CORE_MODULES)
def test_core_module_imports_no_ros_and_no_matplotlib(name):
    assert imported_after(f"import zshaper_ros.{name}") == []


def test_the_design_command_runs_without_ros():
    """``zshaper design`` and ``sensitivity`` need neither ROS nor matplotlib
    (only ``demo`` and ``--plot`` load them)."""
    code = ("import contextlib, io\nfrom zshaper_ros.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['design', '--shaper', 'ei', '--humps', '2', '--frequency', '4',"
            " '--zeta', '0.05', '--rate-hz', '500', '--json']) == 0\n"
            "    assert main(['sensitivity', '--shaper', 'zvd', '--frequency', '4']) == 0\n")
    assert imported_after(code) == []


@pytest.mark.parametrize("name", CORE_MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(f"zshaper_ros.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             report=True, verbose=False)
    assert result.failed == 0, f"{result.failed} docstring example(s) of {name} failed"
    if name in DOCUMENTED:
        assert result.attempted > 0


@pytest.mark.parametrize("qualname", [
    "design.design", "design.design_modes", "realize.realize",
    "analysis.residual_vibration", "analysis.taps_vibration", "analysis.sensitivity",
    "analysis.insensitivity", "analysis.insensitivity_band",
])
def test_public_functions_have_numpydoc_sections(qualname):
    module, name = qualname.split(".")
    doc = getattr(importlib.import_module(f"zshaper_ros.{module}"), name).__doc__
    for section in ("Parameters", "Returns", "Examples"):
        assert f"\n    {section}\n    {'-' * len(section)}\n" in doc, (qualname, section)
    assert ">>> " in doc
