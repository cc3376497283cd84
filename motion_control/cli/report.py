"""``report``: a bag → tracking-error plots (PNG) and a per-law table (printed and Markdown).

  report out/demo/bag [-o out/demo/report]

Reads /joint_states, /motion_controller/reference and /error, /effort_controller/commands and
/parameter_events (where the law was switched). Plots: q and q_d per joint, ‖e‖, τ against
its limits, with the switches marked. Table per law segment: RMS and max error, saturated
commands, and the loop rate (commands per second of recording time, period p50/p99).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion_control.bag.reader import Bag, BagError, read_bag
from motion_control.ros.messages import stamp_to_sec


@dataclass
class Series:
    t: np.ndarray  # (K,) stamp, s
    x: np.ndarray  # (K, n)


def _stamp(msg) -> float:
    return stamp_to_sec(msg.header.stamp)


def _deserialize(bag: Bag, topic: str):
    from rclpy.serialization import deserialize_message

    from motion_control.cli.record import message_class

    cls = message_class(bag.topics[topic])
    return [(m, deserialize_message(m.data, cls)) for m in bag.on(topic)]


def _series(msgs, field: str) -> Series:
    if not msgs:
        return Series(np.empty(0), np.empty((0, 0)))
    return Series(np.array([_stamp(d) for _, d in msgs]),
                  np.array([list(getattr(d, field)) for _, d in msgs]))


def _derived_error(refs, states) -> Series:
    """e = q_d − q from ~/reference and /joint_states of the same stamp (no ~/error)."""
    names = list(refs[0][1].name)
    by_stamp = {}
    for _, s in states:
        idx = [list(s.name).index(j) for j in names] if set(names) <= set(s.name) else None
        if idx is not None:
            by_stamp[_stamp(s)] = np.array(s.position)[idx]
    t, e = [], []
    for _, r in refs:
        q = by_stamp.get(_stamp(r))
        if q is not None:
            t.append(_stamp(r))
            e.append(np.array(r.position) - q)
    return Series(np.array(t), np.array(e) if e else np.empty((0, len(names))))


def law_switches(bag: Bag, node: str = "motion_controller") -> list[tuple[int, str]]:
    """(publish time ns, new law) for each change of the controller parameter."""
    if "/parameter_events" not in bag.topics:
        return []
    out = []
    for raw, ev in _deserialize(bag, "/parameter_events"):
        if not ev.node.endswith(node):
            continue
        for p in list(ev.changed_parameters) + list(ev.new_parameters):
            if p.name == "controller" and p.value.string_value:
                out.append((raw.publish_time, p.value.string_value))
    return out


def analyse(bag: Bag, effort_limit: np.ndarray | None = None):
    """Segments per law with their statistics, and the series the plots use."""
    from motion_control.core.metrics import Segment

    refs = _deserialize(bag, "/motion_controller/reference") \
        if "/motion_controller/reference" in bag.topics else []
    errs = _deserialize(bag, "/motion_controller/error") \
        if "/motion_controller/error" in bag.topics else []
    states = _deserialize(bag, "/joint_states") if "/joint_states" in bag.topics else []
    if not refs:
        raise BagError(f"{bag.path} has no /motion_controller/reference messages: nothing to "
                       f"report (topics: {sorted(bag.topics)})")
    switches = law_switches(bag)
    first_law = bag.custom_data.get("controller", "")
    # the law in force for each reference message: the last switch published before it
    times = [raw.publish_time for raw, _ in refs]
    law_of = []
    k = 0
    current = first_law or (switches[0][1] if switches and switches[0][0] <= times[0] else "?")
    for t in times:
        while k < len(switches) and switches[k][0] <= t:
            current = switches[k][1]
            k += 1
        law_of.append(current)
    ref_t = np.array([_stamp(d) for _, d in refs])
    tau = np.array([list(d.effort) for _, d in refs])
    err = _series(errs, "position") if errs else _derived_error(refs, states)
    wall = np.array(times) * 1e-9
    if effort_limit is None:
        effort_limit = np.full(tau.shape[1], np.inf)
    saturated = np.any(np.abs(tau) >= effort_limit - 1e-9, axis=1)
    segments: list[Segment] = []
    marks: list[float] = []
    start = 0
    for i in range(1, len(law_of) + 1):
        if i == len(law_of) or law_of[i] != law_of[start]:
            sel = slice(start, i)
            t0, t1 = ref_t[start], ref_t[i - 1]
            emask = (err.t >= t0) & (err.t <= t1)
            e = err.x[emask] if err.x.size else np.zeros((0, tau.shape[1]))
            period = np.diff(wall[sel])
            rate = (i - start) / (wall[i - 1] - wall[start]) if i - start > 1 else np.nan
            norms = np.linalg.norm(e, axis=1) if len(e) else np.array([np.nan])
            segments.append(Segment(
                law_of[start], float(t1 - t0), float(np.sqrt(np.mean(norms**2))),
                float(np.abs(e).max()) if len(e) else float("nan"),
                int(saturated[sel].sum()), float(rate),
                float(np.median(period) * 1e3) if len(period) else float("nan"),
                float(np.percentile(period, 99) * 1e3) if len(period) else float("nan")))
            if i < len(law_of):
                marks.append(float(ref_t[i]))
            start = i
    q = _series(states, "position")
    return segments, marks, {"ref_t": ref_t, "q_d": np.array([list(d.position) for _, d in refs]),
                             "tau": tau, "err": err, "q": q, "limit": effort_limit,
                             "names": list(refs[0][1].name)}


def table_with_periods(segments) -> str:
    rows = ["| law | duration [s] | RMS ‖e‖ [rad] | max \\|e_i\\| [rad] | saturated | "
            "rate [Hz] | period p50 / p99 [ms] |", "|---|---:|---:|---:|---:|---:|---:|"]
    for s in segments:
        rows.append(f"| {s.law} | {s.duration:.2f} | {s.rms_error:.2e} | {s.max_error:.2e} | "
                    f"{s.saturations} | {s.loop_rate:,.0f} | {s.period_p50_ms:.3f} / "
                    f"{s.period_p99_ms:.3f} |")
    return "\n".join(rows)


def plot(out: Path, marks: list[float], data: dict) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    names, ref_t, q_d = data["names"], data["ref_t"], data["q_d"]
    n = len(names)
    q = data["q"]
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        if q.x.size:
            ax.plot(q.t, q.x[:, j], label="q", lw=1.2)
        ax.plot(ref_t, q_d[:, j], "--", label="q_d", lw=1.0)
        ax.set_ylabel(names[j].split("_")[-1] if "_" in names[j] else names[j], fontsize=8)
        for m in marks:
            ax.axvline(m, color="gray", lw=0.8, ls=":")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("sim time [s]")
    fig.suptitle("joint positions and references (dotted: law switches)")
    fig.tight_layout()
    paths.append(out / "joints.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    err = data["err"]
    fig, ax = plt.subplots(figsize=(9, 3))
    if err.x.size:
        ax.semilogy(err.t, np.maximum(np.linalg.norm(err.x, axis=1), 1e-12))
    for m in marks:
        ax.axvline(m, color="gray", lw=0.8, ls=":")
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("‖e‖ [rad]")
    ax.set_title("tracking error norm")
    fig.tight_layout()
    paths.append(out / "error.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    tau, limit = data["tau"], data["limit"]
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(ref_t, tau[:, j], lw=1.0)
        if np.isfinite(limit[j]):
            ax.axhline(limit[j], color="r", ls="--", lw=0.8)
            ax.axhline(-limit[j], color="r", ls="--", lw=0.8)
        ax.set_ylabel(f"τ{j + 1} [N m]", fontsize=8)
        for m in marks:
            ax.axvline(m, color="gray", lw=0.8, ls=":")
    axes[-1, 0].set_xlabel("sim time [s]")
    fig.suptitle("commanded torque and its limits (red)")
    fig.tight_layout()
    paths.append(out / "torque.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)
    return paths


def make_report(bag_path: str | Path, out: str | Path | None = None) -> tuple[Path, str]:
    """Write the PNGs and report.md for a bag; return the folder and the table."""
    bag = read_bag(bag_path)
    out = Path(out) if out else Path(str(Path(bag_path).resolve()) + "_report")
    out.mkdir(parents=True, exist_ok=True)
    limit = None
    if "effort_limit" in bag.custom_data:
        limit = np.array([float(x) for x in bag.custom_data["effort_limit"].split(",")])
    segments, marks, data = analyse(bag, limit)
    paths = plot(out, marks, data)
    table = table_with_periods(segments)
    md = [f"# Report for `{bag_path}`", "", table, ""]
    if bag.truncated:
        md.insert(1, "\n(the bag ends early: its recorder was killed; complete chunks only)")
    md += [f"![{p.stem}]({p.name})" for p in paths]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return out, table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="report", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("-o", "--output", help="folder for the PNGs and report.md "
                                          "(default <bag>_report)")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        out, table = make_report(args.bag, args.output)
    except BagError as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2
    print(table)
    print(f"report: {out}/report.md, {out}/joints.png, error.png, torque.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
