"""The tree's promises: the core never imports rclpy, the README's parameter tables are the
schema's, and the examples run."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from motion_control.core import parameters
from sim_bridge.parameters import SIM

ROOT = Path(__file__).resolve().parent.parent
#: the pure layers: no rclpy, no ROS message package, in any of their modules
PURE = [*sorted((ROOT / "motion_control" / "core").rglob("*.py")),
        *(ROOT / "sim_bridge" / f for f in ("core.py", "world.py", "parameters.py",
                                           "closed_loop.py"))]
ROS = re.compile(r"^(rclpy|rcl_interfaces|builtin_interfaces|rosgraph_msgs|\w+_msgs)(\.|$)")


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", PURE, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_core_never_imports_rclpy_or_a_message_package(path):
    bad = sorted(m for m in imported_modules(path) if ROS.match(m))
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}: move that part to motion_control.ros"


def test_importing_the_whole_core_loads_no_ros_module():
    """Transitively too: every pure module imported, then sys.modules holds nothing of ROS."""
    mods = [".".join(p.relative_to(ROOT).with_suffix("").parts) for p in PURE]
    mods = [m.removesuffix(".__init__") for m in mods]
    code = (f"import sys\nfor m in {mods!r}: __import__(m)\n"
            "print(sorted(k for k in sys.modules if k.split('.')[0] == 'rclpy' "
            "or k.split('.')[0].endswith('_msgs')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def readme_table(which: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- parameters:{which} -->\n(.*?)\n<!-- /parameters -->", text, re.S)
    assert m, f"README.md has no <!-- parameters:{which} --> block"
    return m.group(1).strip()


@pytest.mark.parametrize(("which", "schema"), [("controller", parameters.CONTROLLER),
                                               ("sim", SIM)])
def test_the_readme_parameter_tables_are_the_schema(which, schema):
    """Regenerate with: python -m motion_control.core.parameters [sim]"""
    assert readme_table(which) == parameters.markdown(schema)


def test_every_schema_entry_is_well_formed():
    for p in (*parameters.CONTROLLER, *SIM):
        assert len(p.description) >= 15, p  # a sentence, not a placeholder
        p.check(p.default)  # every default passes its own declaration
    assert len({p.name for p in parameters.CONTROLLER}) == len(parameters.CONTROLLER)


EXAMPLES = {
    "pd_plus_pendulum.py": (r"max \|e\| after 1 s = ([0-9.e+-]+) rad", 1e-3),
    "computed_torque_iiwa.py": (r"final \|e\| = ([0-9.e+-]+) rad", 1e-5),
    "se3_regulation.py": (r"pose error ([0-9.e+-]+)", 1e-6),
}


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_each_example_runs_and_reaches_its_goal(name):
    out = subprocess.run([sys.executable, str(ROOT / "examples" / name)], capture_output=True,
                         text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    pattern, bound = EXAMPLES[name]
    m = re.search(pattern, out.stdout)
    assert m, out.stdout
    assert float(m.group(1)) < bound, out.stdout


LAW_MODULES = sorted(f"laws.{p.stem}" for p in (ROOT / "motion_control/core/laws").glob("*.py")
                     if p.stem not in ("__init__", "base", "task_base"))


@pytest.mark.parametrize("name", [*LAW_MODULES, "controller"])
def test_each_laws_docstring_example_runs(name):
    """The example in each law's docstring (and ControllerCore's) is a doctest: it must run
    and print what it says."""
    import doctest
    import importlib

    module = importlib.import_module(f"motion_control.core.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0, f"{name} has no example"
