"""The package's Fast DDS profile: chosen only when the user has none (pure), a valid Fast DDS
profile, and its effect on a real controller over DDS: the writers' event thread no longer
wakes for every sample sent (counted from /proc, against a user's own profile)."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from motion_control.ros.middleware import (
    CWD_PROFILES,
    PROFILE_VARIABLES,
    chosen_profile,
    profile_path,
)

from ros_helpers import System, threads

FASTDDS_XMLNS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


@pytest.mark.parametrize("rmw", ["", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"])
def test_with_fast_dds_and_no_profile_of_the_users_the_package_profile_is_chosen(rmw, tmp_path):
    env = {"RMW_IMPLEMENTATION": rmw} if rmw else {}
    assert chosen_profile(env, tmp_path) == profile_path()
    assert profile_path().is_file()


@pytest.mark.parametrize("env", [
    *({name: "/home/me/my_profiles.xml"} for name in PROFILE_VARIABLES),
    {"SKIP_DEFAULT_XML": "1"},
    {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"},
    {"RMW_IMPLEMENTATION": "rmw_zenoh_cpp"},
], ids=lambda e: "+".join(e))
def test_a_profile_of_the_users_or_another_middleware_is_left_alone(env, tmp_path):
    assert chosen_profile(env, tmp_path) is None


def test_an_install_without_the_profile_file_runs_fast_dds_as_it_comes(tmp_path, monkeypatch):
    import motion_control.ros.middleware as middleware

    monkeypatch.setattr(middleware, "profile_path", lambda: tmp_path / "missing.xml")
    assert chosen_profile({}, tmp_path) is None


@pytest.mark.parametrize("name", CWD_PROFILES)
def test_a_default_profile_file_in_the_working_directory_is_the_users(name, tmp_path):
    (tmp_path / name).write_text("<profiles/>")
    assert chosen_profile({}, tmp_path) is None


def test_the_profile_is_a_default_data_writer_profile_that_suppresses_nacks_a_few_periods():
    root = ET.parse(profile_path()).getroot()
    assert root.tag == f"{FASTDDS_XMLNS}profiles"
    writer = root.find(f"{FASTDDS_XMLNS}data_writer")
    assert writer is not None and writer.get("is_default_profile") == "true"
    d = writer.find(f"{FASTDDS_XMLNS}times/{FASTDDS_XMLNS}nackSupressionDuration")
    seconds = int(d.findtext(f"{FASTDDS_XMLNS}sec")) + \
        int(d.findtext(f"{FASTDDS_XMLNS}nanosec")) * 1e-9
    # longer than a 1 kHz period (else its timer still fires about once per sample there),
    # no longer than Fast DDS's own NACK response delay (5 ms): a repair waits no more
    assert 1e-3 < seconds <= 5e-3
    # nothing a ROS QoS sets: the nodes' code keeps choosing reliability, history, depth
    assert writer.find(f"{FASTDDS_XMLNS}qos") is None and \
        writer.find(f"{FASTDDS_XMLNS}topic") is None


def _event_thread_wakes(pid: int) -> int:
    """Voluntary context switches, so far, of the process's Fast DDS event threads."""
    total = 0
    for tid, name in threads(pid).items():
        if not name.startswith("dds.ev"):
            continue
        try:
            for line in Path(f"/proc/{pid}/task/{tid}/status").read_text().splitlines():
                if line.startswith("voluntary_ctxt_switches"):
                    total += int(line.split()[1])
        except OSError:  # the thread ended
            continue
    return total


def _wakes_per_state(tmp_path: Path, env: dict[str, str] | None) -> float:
    """A lockstep sim and controller; the controller's event-thread wakes per state handled
    over 2 s (its /diagnostics count)."""
    with System(tmp_path, env=env) as s:
        s.probe.wait_for(lambda: int(s.latest_diag().get("states", "0")) > 2000, 60,
                         "the controller to handle 2000 states")
        ctl = s.procs[1].popen.pid
        n0, w0 = int(s.latest_diag()["states"]), _event_thread_wakes(ctl)
        s.probe.spin_for(2.0)
        n1, w1 = int(s.latest_diag()["states"]), _event_thread_wakes(ctl)
    assert n1 - n0 > 1000, "the lockstep loop barely ran"
    for p in s.procs:  # Fast DDS took the profile without a complaint
        assert "XMLP" not in p.output() and "XMLProfileManager" not in p.output(), p.output()
    return (w1 - w0) / (n1 - n0)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="no /proc task list")
@pytest.mark.skipif(chosen_profile(os.environ, Path.cwd()) is None,
                    reason="this environment has a Fast DDS profile of its own, or no Fast DDS")
@pytest.mark.timeout(180)
def test_with_the_package_profile_the_writers_event_thread_does_not_wake_per_sample(tmp_path):
    """With Fast DDS's default (here a user's own profile that writes out its 0), every sample
    a reliable writer sends a reader in another process arms a 0 s NACK-suppression timer: the
    controller's event thread wakes several times per state (its command goes to the sim and
    the probe, its reference to the probe; measured 7-14 on a quiet machine, 4.8-5.6 on a
    loaded one, where the event thread takes several timers per wake). With the package's
    profile each reader's timer fires at most every 5 ms (measured 0.3-1.7 per state). The
    bound is a factor of 2: a full suite once measured 5.6 against 1.7 (3.3), below the
    factor of 4 this asked first; a profile not taken gives about 1."""
    own = tmp_path / "my_profiles.xml"  # Fast DDS's default, written out by a user
    own.write_text(profile_path().read_text().replace("<nanosec>5000000</nanosec>",
                                                      "<nanosec>0</nanosec>"))
    assert "<nanosec>0</nanosec>" in own.read_text()
    default = _wakes_per_state(tmp_path, {"FASTRTPS_DEFAULT_PROFILES_FILE": str(own)})
    ours = _wakes_per_state(tmp_path, None)
    print(f"event-thread wakes per state: {default:.3f} with the user's profile, "
          f"{ours:.3f} with the package's")
    assert default > 1.0
    assert ours < default / 2
