"""Recording the default topics during a 1 kHz lockstep run (iiwa, two processes): the loop
rate with a recorder as a ratio to the rate without it, and the messages the recorder lost.

Paired in one run: one sim and one controller run throughout, and windows alternate: alone,
recorded, alone, ... (``--rounds`` recorded ones). For each, ``record`` (no topics: the
package's) starts, the loop settles (discovery stalls a process for up to ~0.5 s), a window
is measured, the recorder stops. Each ratio is the recorded window's rate over the mean of the
alone windows before and after it, so the machine's swings between runs (the same loop 2.5x
faster on one machine than another, ±15 % between runs on one) and its drift within one do
not enter a ratio. Each bag is checked: every 1 ms state stamp from its first
to its last, every command of those states, ``~/reference`` every ``monitor_every`` ms.

``--how controller`` records with the controller's ``record_bag`` parameter instead (the bag
written from inside its process, set and cleared over SetParameters); ``--how both`` measures
the two ways in each round, each against the alone windows on either side of it.

Run: python bench/bench_record.py [--rounds 5] [--seconds 4] [--how record|controller|both]
     [-- RECORD ARGS...]
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_ros_loop import env, probe, start_nodes, terminate

from motion_control.bag.reader import read_bag
from motion_control.core import parameters
from motion_control.core.controller import ANSWER_LABEL
from motion_control.core.robots import config_dir
from motion_control.ros.cdr import JointStateReader, read_command

SETTLE = 4.0  # s after the recorder starts before its window: its wait for discovery
#              (0.5-2 s), the match and the stall discovery brings the nodes


def stamp_ns(state) -> int:
    return state.sec * 10**9 + state.nanosec


def lost(bag_dir: Path) -> dict[str, int]:
    """What the bag misses: states between its first and last stamp, commands of the states
    between its first and last command (each names its state in its label), and gaps in
    ~/reference."""
    bag = read_bag(bag_dir)
    reader = JointStateReader()
    stamps = np.unique([stamp_ns(reader.read(m.data)) for m in bag.on("/joint_states")])
    steps = int((stamps[-1] - stamps[0]) // 1_000_000) + 1
    answered = {int(label.removeprefix(ANSWER_LABEL)) for label in
                (read_command(m.data).label for m in bag.on("/effort_controller/commands"))
                if label.startswith(ANSWER_LABEL)}
    every = parameters.defaults(parameters.NODE)["monitor_every"]
    refs = np.unique([stamp_ns(reader.read(m.data))
                      for m in bag.on("/motion_controller/reference")])
    # from the first command recorded to the last (each topic's recording starts when
    # discovery matches it: up to a second apart)
    first, last = min(answered), max(answered)
    return {"states": steps - len(stamps), "of": steps,
            "commands": sum(1 for s in stamps if first <= s <= last and int(s) not in answered),
            "reference gaps": int(np.sum(np.diff(refs) != every * 1_000_000))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=4.0, help="s per window")
    ap.add_argument("--how", choices=("record", "controller", "both"), default="record",
                    help="a record process, the controller's record_bag, or both in turn")
    ap.add_argument("record_args", nargs="*", help="more arguments for record (after --)")
    args = ap.parse_args()
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    hows = ["record", "controller"] if args.how == "both" else [args.how]

    e = env()
    nodes = start_nodes(["sim_bridge.node", "motion_control.ros.controller_node"],
                        ["--params-file", str(config_dir() / "iiwa.yaml")], e)
    seen: list[tuple[float, int]] = []

    def on_diag(m) -> None:
        for st in m.status:
            if "motion_controller:" in st.name:
                states = {kv.key: kv.value for kv in st.values}["states"]
                seen.append((time.monotonic(), int(states)))

    rows: dict[str, list] = {how: [] for how in hows}
    try:
        with probe(e, "bench") as (node, ex), tempfile.TemporaryDirectory() as tmp:
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
            params = node.create_client(SetParameters, "/motion_controller/set_parameters")

            def record_bag(path: str) -> None:
                req = SetParameters.Request(parameters=[Parameter(
                    name="record_bag", value=ParameterValue(
                        type=ParameterType.PARAMETER_STRING, string_value=path))])
                future = params.call_async(req)
                end = time.monotonic() + 30
                while not future.done() and time.monotonic() < end:
                    ex.spin_once(timeout_sec=0.05)
                result = future.result().results[0] if future.done() else None
                if result is None or not result.successful:
                    raise SystemExit(f"record_bag {path!r}: {result}")

            def spin(seconds: float) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    ex.spin_once(timeout_sec=0.05)

            def window() -> float:
                k = len(seen)
                spin(args.seconds)
                (t0, n0), (t1, n1) = seen[k], seen[-1]
                return (n1 - n0) / (t1 - t0)

            end = time.monotonic() + 60
            while (not seen or seen[-1][1] < 1000) and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
            spin(2.0)
            alone = [window()]
            for r in range(args.rounds):
                for how in hows:
                    bag = Path(tmp) / f"{how}{r}"
                    if how == "record":
                        rec = subprocess.Popen(
                            [sys.executable, "-m", "motion_control.cli.record", "-o", str(bag),
                             "--quiet", *args.record_args], env=e, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
                        spin(SETTLE)
                    else:  # no participant, no discovery: the loop settles at once
                        record_bag(str(bag))
                        spin(1.0)
                    recorded = window()
                    if how == "record":
                        rec.send_signal(signal.SIGINT)
                        rec.wait(60)
                    else:
                        record_bag("")
                    spin(1.0)
                    alone.append(window())
                    base = (alone[-2] + alone[-1]) / 2
                    rows[how].append((base, recorded, lost(bag)))
                    print(f"round {r + 1}, {how}: alone {alone[-2]:6.0f} before, "
                          f"{alone[-1]:6.0f} after, recorded {recorded:6.0f} it/s: ratio "
                          f"{recorded / base:.2f}; lost {rows[how][-1][2]}", flush=True)
    finally:
        terminate(list(reversed(nodes)), signal.SIGINT, 20)
    for how, got in rows.items():
        ratios = [b / a for a, b, _ in got]
        print(f"{how}: recording / alone, {len(got)} paired windows of {args.seconds:.0f} s: "
              f"median {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max "
              f"{max(ratios):.2f}); alone median {statistics.median(a for a, _, _ in got):.0f} "
              f"it/s; lost in all bags: {sum(x['states'] for *_, x in got)} states of "
              f"{sum(x['of'] for *_, x in got)}, {sum(x['commands'] for *_, x in got)} "
              f"commands, {sum(x['reference gaps'] for *_, x in got)} reference gaps")


if __name__ == "__main__":
    main()
