"""The sim and the controller on two "hosts": two network namespaces joined by a veth pair,
one node in each, Fast DDS over UDP between them (discovery range SUBNET inside the
namespaces; nothing leaves the machine). The lockstep loop must close across the link; the
sim's state→command latency is reported next to the same figure with both nodes on one host.

Needs root (ip netns); skipped with the reason elsewhere.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from motion_control.cli.demo import stop

from ros_helpers import CONFIG, fresh_domain

pytestmark = pytest.mark.timeout(180)

PROBE = r"""
import json, sys, time
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from motion_control.ros.messages import stamp_to_sec
rclpy.init()
node = rclpy.create_node("two_host_probe")
seen = {"sim_time": -1.0, "diag": {}}
def on_state(m):
    seen["sim_time"] = stamp_to_sec(m.header.stamp)
def on_diag(m):
    for st in m.status:
        if "simulator" in st.name:
            seen["diag"] = {k.key: k.value for k in st.values}
node.create_subscription(JointState, "/joint_states", on_state, 10)
node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
end = time.monotonic() + float(sys.argv[1])
target = float(sys.argv[2])
def measured():  # a diagnostics message from after the first answered step, not before it
    return seen["diag"].get("latency_us_median", "nan") != "nan"
while time.monotonic() < end and (seen["sim_time"] < target or not measured()):
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(seen), flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, timeout=20)


def can_make_namespaces() -> str | None:
    """None when network namespaces can be made here, else why not."""
    if os.geteuid() != 0:
        return "needs root to create network namespaces"
    if shutil.which("ip") is None:
        return "no ip(8) command"
    name = f"mc_check_{os.getpid()}"
    try:
        sh("ip", "netns", "add", name)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        return f"ip netns add failed: {exc}"
    sh("ip", "netns", "del", name)
    return None


@contextlib.contextmanager
def two_hosts():
    """Namespaces (a, b) joined by veth, 10.213.k.1 and 10.213.k.2; removed afterwards."""
    k = os.getpid() % 250
    a, b = f"mc_a_{os.getpid()}", f"mc_b_{os.getpid()}"
    va, vb = f"mcva{k}", f"mcvb{k}"
    try:
        sh("ip", "netns", "add", a)
        sh("ip", "netns", "add", b)
        sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        sh("ip", "link", "set", va, "netns", a)
        sh("ip", "link", "set", vb, "netns", b)
        for ns, dev, ip in ((a, va, f"10.213.{k}.1/24"), (b, vb, f"10.213.{k}.2/24")):
            sh("ip", "-n", ns, "addr", "add", ip, "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
            sh("ip", "-n", ns, "route", "add", "default", "dev", dev)  # DDS multicast too
        yield a, b
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)


def run_pair(tmp_path, domain: int, ns_sim: str | None, ns_ctl: str | None,
             seconds: float = 30.0, target: float = 2.0) -> dict:
    """sim (lockstep) and controller, each in its namespace (None: this one); a probe beside
    the sim until sim time ``target``; returns what the probe saw."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "PYTHONUNBUFFERED": "1",
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET" if ns_sim else "LOCALHOST"}
    params = ["--ros-args", "--params-file", str(CONFIG / "iiwa.yaml")]

    def cmd(ns, argv):
        return (["ip", "netns", "exec", ns] if ns else []) + argv

    procs = []
    try:
        for ns, mod in ((ns_sim, "sim_bridge.node"),
                        (ns_ctl, "motion_control.ros.controller_node")):
            log = open(tmp_path / f"{mod}.{ns or 'host'}.log", "w")  # noqa: SIM115
            procs.append(subprocess.Popen(cmd(ns, [sys.executable, "-m", mod, *params]),
                                          env=env, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True))
        out = subprocess.run(cmd(ns_sim, [sys.executable, "-c", PROBE, str(seconds),
                                          str(target)]),
                             env=env, capture_output=True, text=True, timeout=seconds + 30)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        stop(procs)  # SIGINT, then SIGKILL of the group after 10 s


def test_the_loop_closes_between_two_hosts_and_its_latency_is_reported(tmp_path):
    why = can_make_namespaces()
    if why:
        pytest.skip(why)
    same = run_pair(tmp_path, fresh_domain(), None, None)
    with two_hosts() as (a, b):
        t0 = time.monotonic()
        apart = run_pair(tmp_path, fresh_domain(), a, b)
        wall = time.monotonic() - t0
    assert same["sim_time"] >= 2.0, same
    assert apart["sim_time"] >= 2.0, (apart, [p.read_text()[-2000:]
                                              for p in tmp_path.glob("*.log")])
    lat_same = float(same["diag"]["latency_us_median"])
    lat_apart = float(apart["diag"]["latency_us_median"])
    print(f"\nstate->command latency, median: same host {lat_same:.0f} µs, two hosts (veth) "
          f"{lat_apart:.0f} µs; lockstep reached sim time 2 s in {wall:.1f} s wall")
    assert 0 < lat_same < 20000 and 0 < lat_apart < 20000
