"""send_trajectory, the panda params file, and robot_description alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState

from motion_control.core import settings
from motion_control.core.laws import JOINT_LAWS
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS

from ros_helpers import CONFIG, Q0, Session, fresh_domain, stamp

pytestmark = pytest.mark.timeout(180)


# --------------------------------------------------------------------------- send_trajectory
def test_send_trajectory_from_a_yaml_file_moves_only_its_joints_and_param_sets_the_law(system):
    import subprocess

    from ros_helpers import BIN, ros_env

    system.wait_sim_time(0.2)
    t = system.sim_time()
    done = subprocess.run([str(BIN / "send_trajectory"), "--file",
                           str(CONFIG / "trajectory_example.yaml")],
                          env=ros_env(system.domain), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    system.probe.spin_for(0.3)  # catch up with what was published while we waited
    assert system.sim_time() > t
    system.wait_sim_time(system.sim_time() + 4.5)  # 4 s of trajectory, sent by now
    q = system.q()
    np.testing.assert_allclose(q[[1, 3, 5]], [0.5, -1.0, 0.8], atol=2e-3)  # the file's last point
    np.testing.assert_allclose(q[[0, 2, 4, 6]], Q0[[0, 2, 4, 6]], atol=2e-3)  # others held
    _param_command_gets_sets_and_describes_as_ros2_param_does(system)  # the same system


def test_send_trajectory_refuses_bad_arguments_and_times_out_without_controller(tmp_path):
    import subprocess

    from ros_helpers import BIN, ros_env

    env = ros_env(fresh_domain())
    bad = tmp_path / "bad.yaml"
    bad.write_text("joint_names: [a]\npoints:\n  - positions: [1.0]\n    time_from_start: 0.0\n"
                   "  - positions: [2.0]\n    time_from_start: 0.0\n")
    r = subprocess.run([str(BIN / "send_trajectory"), "--file", str(bad)], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "strictly increasing" in r.stderr
    for args, why in ((["--target", "0.5,0,0.6,1,0,0"], "a pose is 7 numbers"),
                      (["--target", "0.5,0,0.6,2,0,0,0"], "unit"),
                      (["--pose", "0.5,0,0.6,1,0,0,0"], "as many --time as --pose"),
                      (["--joints", "a", "--point", "1", "--time", "1", "--target",
                        "0.5,0,0.6,1,0,0,0"], "exactly one of")):
        r = subprocess.run([str(BIN / "send_trajectory"), *args], env=env, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, \
            (args, r.stderr)
    r = subprocess.run([str(BIN / "send_trajectory"), "--joints", "a", "--point", "1.0",
                        "--time", "1.0", "--wait", "1.0"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 3 and "no controller subscribes" in r.stderr
    assert "Traceback" not in r.stderr


def _param_command_gets_sets_and_describes_as_ros2_param_does(system) -> None:
    """``param``: the SetParameters refusal is printed as ros2 param set prints it, with the
    node's reason word for word (the reason asked for directly through the service)."""
    import subprocess

    from ros_helpers import BIN, parameter_value, ros_env

    env = ros_env(system.domain)

    def param(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(BIN / "param"), *args], env=env, capture_output=True,
                              text=True, timeout=60)

    r = param("get", "/motion_controller", "controller")
    assert r.returncode == 0 and r.stdout.strip() == "String value is: inverse_dynamics", r
    client = system.probe.node.create_client(SetParameters, "/motion_controller/set_parameters")
    direct = system.probe.call(client, SetParameters.Request(parameters=[ParameterMsg(
        name="natural_frequency", value=parameter_value(-3.0))])).results[0]
    assert not direct.successful and direct.reason
    r = param("set", "/motion_controller", "natural_frequency", "-3.0")
    assert r.returncode == 1 and r.stderr.strip() == f"Setting parameter failed: {direct.reason}"
    r = param("set", "/motion_controller", "controller", "pd_plus")
    assert r.returncode == 0 and r.stdout.strip() == "Set parameter successful"
    assert param("get", "/motion_controller", "controller").stdout.strip() == \
        "String value is: pd_plus"
    r = param("describe", "/motion_controller", "natural_frequency")
    assert r.returncode == 0 and "Type: double" in r.stdout and "Min value: 0.0" in r.stdout
    assert "controller" in param("list", "/motion_controller").stdout.split()
    r = param("get", "/nobody", "controller", "--timeout", "1")
    assert r.returncode == 1 and "Node not found" in r.stderr


def test_panda_params_file_runs_the_reduced_model_with_held_fingers(tmp_path):
    panda = str(CONFIG / "panda.yaml")
    with Session(tmp_path) as session:
        states: list[JointState] = []
        session.probe.node.create_subscription(JointState, "/joint_states", states.append, 100)
        for name in ("sim", "controller"):
            session.start(name, "--ros-args", "--params-file", panda)
        session.probe.wait_for(lambda: states and stamp(states[-1]) > 1.0, 60,
                               "1 s of panda sim time")
        s = states[-1]
        assert list(s.name)[-2:] == ["panda_finger_joint1", "panda_finger_joint2"]
        q0 = BUILTIN_ROBOTS["panda"].home
        np.testing.assert_allclose(s.position[:7], q0, atol=2e-3)  # held by inverse dynamics


def test_robot_description_alone_brings_up_sim_and_controller_on_that_arm(tmp_path):
    """A params file with only the xarm6 URDF text as robot_description (no robot, no joints):
    both nodes run the xarm6, and every joint law holds it with the derived defaults."""
    urdf = (Path(__import__("pybullet_data").getDataPath()) / "xarm/xarm6_robot.urdf").read_text()
    model = RobotModel(urdf)
    params = tmp_path / "xarm6_description.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "robot_description": urdf, "initial_positions": list(BUILTIN_ROBOTS["xarm6"].home)}}}))
    with Session(tmp_path) as session:
        probe = session.probe
        states: list[JointState] = []
        probe.node.create_subscription(JointState, "/joint_states", states.append, 100)
        client = probe.node.create_client(SetParameters, "/motion_controller/set_parameters")
        session.start("sim", "--ros-args", "--params-file", str(params))
        ctl = session.start("controller", "--ros-args", "--params-file", str(params))
        probe.wait_for(lambda: len(states) > 100, 30, "states from the sim")
        assert list(states[-1].name) == [f"joint{i}" for i in range(1, 7)]
        q0 = np.array(states[-1].position)
        for law in JOINT_LAWS:
            req = SetParameters.Request(parameters=[ParameterMsg(
                name="controller", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                        string_value=law))])
            res = probe.call(client, req).results[0]
            assert res.successful, (law, res.reason)
            q_switch = np.array(states[-1].position)
            n0 = len(states)
            # 3 s: the derived PD gains leave some coupled modes lightly damped (test_safety)
            probe.wait_for(lambda n=n0: len(states) > n + 3000, 60, f"3 s under {law}")
            q = np.array(states[-1].position)
            rest = 0.1 if law == "pid" else 0.05  # pid's slow integral still settling
            assert np.abs(np.array(states[-1].velocity)).max() < rest, law
            if law == "pd":  # the seed: a steady error under gravity, e = K_p⁻¹ g(q)
                kp = settings.build(model, {"controller": "pd"}, q=q_switch).law.kp
                np.testing.assert_allclose(q0 - q, model.gravity(q) / kp, atol=0.01)
            elif law != "pid":  # pid removes that error slowly (K_i = ω³ M̄ / 27)
                assert np.abs(q - q0).max() < 0.01, (law, q - q0)
        assert "joint(s)" not in ctl.output()
        assert "xarm6" in ctl.output()  # the model the controller built is the xarm6


@pytest.mark.parametrize(("exe", "schema"), [("controller", "CONTROLLER"), ("sim", "SIM")])
def test_help_prints_every_parameter_and_starts_no_node(exe, schema):
    import subprocess

    from motion_control.core import parameters
    from sim_bridge.parameters import SIM

    from ros_helpers import BIN, ros_env

    params = parameters.CONTROLLER if schema == "CONTROLLER" else SIM
    r = subprocess.run([str(BIN / exe), "--help"], capture_output=True, text=True, timeout=60,
                       env=ros_env(fresh_domain()))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: {exe} [--ros-args")
    for p in params:
        assert f"  {p.name} ({p.kind}, default {p.default!r}" in r.stdout, p.name
    assert "[INFO]" not in r.stdout + r.stderr  # no node came up


@pytest.mark.parametrize("exe", ["controller", "sim", "sim_and_controller", "send_trajectory",
                                 "param", "record", "replay", "report", "demo",
                                 "task_to_joint"])
def test_every_help_is_plain_text_and_starts_nothing(exe):
    """issue 14: --help showed reStructuredText's ``quotes``; it must also never start a
    node (controller --help used to)."""
    import subprocess

    from ros_helpers import BIN, ros_env

    r = subprocess.run([str(BIN / exe), "--help"], capture_output=True, text=True, timeout=60,
                       env=ros_env(fresh_domain()))
    assert r.returncode == 0 and r.stdout.startswith("usage:"), (exe, r.stdout, r.stderr)
    assert "``" not in r.stdout and "[INFO]" not in r.stdout + r.stderr, r.stdout


def test_the_readmes_typical_session_runs_start_to_finish(tmp_path):
    """The README's "typical session" block, run as written (its own domain substituted, the
    bag in a scratch folder): every step does what its comment says, and the report of the
    bag it recorded names each law that ran."""
    import os
    import re
    import subprocess

    from ros_helpers import ros_env

    root = CONFIG.parent
    readme = (root / "README.md").read_text()
    block = readme.split("A typical session", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    domain = fresh_domain()
    script = re.sub(r"ROS_DOMAIN_ID=\d+", f"ROS_DOMAIN_ID={domain}", block)
    for d in ("scripts", "config"):
        (tmp_path / d).symlink_to(root / d)
    env = {**ros_env(domain), "MC_VENV": str(root / ".venv")}
    env.pop("VIRTUAL_ENV", None)
    r = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=150)
    out = r.stdout + r.stderr
    assert "Traceback" not in out and "[FATAL]" not in out, out
    assert re.search(r"trajectory accepted: 3 points for 3 joints", out), out
    assert out.count("Set parameter successful") == 2, out
    assert "refused by the controller: trajectory rejected, current motion continues: " \
           "unknown joint names ['lbr_iiwa_joint_9']" in out, out
    assert "target pose accepted" in out, out
    table = [line for line in r.stdout.splitlines() if line.startswith("| ")][1:]
    laws = [row.split("|")[1].strip() for row in table]
    # the recorder may match the controller's topics a second or two late on a loaded
    # machine (it says when each starts): then the first law has no samples in the bag
    assert laws in (["inverse_dynamics", "pd_plus", "task_inverse_dynamics"],
                    ["pd_plus", "task_inverse_dynamics"]), r.stdout
    assert (tmp_path / "run1_report" / "torque.png").is_file()
    assert not os.path.exists(root / "run1")
    # the report of a bag recorded with no options: the first law is named, the task law's
    # time is a task row with position and orientation errors, the limits are the
    # controller's (its diagnostics: the iiwa URDF's), and nothing is Markdown-escaped
    from motion_control.bag.reader import read_bag
    from motion_control.cli.report import analyse
    from motion_control.core.model import RobotModel

    a = analyse(read_bag(tmp_path / "run1"))
    task = a.segments[-1]
    assert task.space == "task" and task.duration > 2.0
    # the switch lands while the file's trajectory still moves the arm (a transient of some
    # mm while the task law stops it); then the smooth move to the target (a step, which
    # tripped the guard, before issue 14) ends on it to well under a millimetre
    assert 0.0 < task.max_error < 0.05
    last = a.task_err.t > a.task_err.t[-1] - 0.5
    assert np.linalg.norm(a.task_err.x[last, :3], axis=1).max() < 1e-3
    assert np.linalg.norm(a.task_err.x[last, 3:], axis=1).max() < 1e-2
    assert a.limit_source == "diagnostics"
    np.testing.assert_allclose(a.limit, RobotModel.from_builtin("iiwa").effort_limit)
    assert " m |" in r.stdout and " rad |" in r.stdout and "\\|" not in r.stdout


def test_the_demo_prints_the_table_report_writes_for_its_bag(tmp_path):
    """issue 14: the demo's table and the report's disagreed (a switch 2.5 s late, a row
    lost). The demo now prints the report of the bag it recorded; ``report`` run afterwards
    on that bag prints the same table, with every one of the demo's laws in it, in order."""
    import subprocess

    from motion_control.cli.demo import LAWS

    from ros_helpers import BIN, ros_env

    env = ros_env(fresh_domain())
    demo = subprocess.run([str(BIN / "demo"), "--out", str(tmp_path / "demo"),
                           "--seconds-per-law", "0.3"], env=env, capture_output=True,
                          text=True, timeout=150)
    assert demo.returncode == 0 and "tracking sane" in demo.stdout, demo.stdout + demo.stderr
    rep = subprocess.run([str(BIN / "report"), str(tmp_path / "demo" / "bag"), "-o",
                          str(tmp_path / "again")], env=env, capture_output=True, text=True,
                         timeout=60)

    def table(text: str) -> list[str]:
        return [line for line in text.splitlines() if line.startswith("|")]

    assert rep.returncode == 0 and table(rep.stdout) == table(demo.stdout), (rep, demo)
    assert [row.split("|")[1].strip() for row in table(rep.stdout)[2:]] == list(LAWS)
