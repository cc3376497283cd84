"""``report``: a bag → tracking-error plots (PNG) and a per-law table (printed and Markdown).

  report out/demo/bag [-o out/demo/report]

Reads /joint_states, the controller's ~/reference, ~/error and ~/task_error (each names the law
that computed it; older bags: /parameter_events by the events' own stamps),
/effort_controller/commands and /diagnostics (effort limits). Segments and switches are in sim
time, from the messages' stamps. Plots: q and q_d per joint, the error norms, τ per joint
against its own limit, switches marked with the law's name. Table per law segment: RMS and
max error norm, saturated commands, commands and their rate.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion_control.bag.reader import Bag, BagError, read_bag
from motion_control.cli import help_text
from motion_control.ros.messages import stamp_to_ns, stamp_to_sec

SIM_CLOCK_BOUND = 10**17  # ns (3 years): a stamp below it is sim time, above it wall time


@dataclass
class Series:
    t: np.ndarray  # (K,) stamp, s
    x: np.ndarray  # (K, n)


def _stamp(msg) -> float:
    return stamp_to_sec(msg.header.stamp)


def _deserialize(bag: Bag, topic: str):
    """(bag message, message) for each of the topic's messages that reads as its type. A
    recorder keeps what came, and a raw subscriber takes bytes that are no message too (a
    bad publisher's): those are skipped, and their count said on stderr."""
    from rclpy.serialization import deserialize_message

    from motion_control.cli.record import message_class

    cls = message_class(bag.topics[topic])
    out, unreadable = [], 0
    for m in bag.on(topic):
        try:
            out.append((m, deserialize_message(m.data, cls)))
        except Exception:  # noqa: BLE001 - rclpy's RMWError (a private class) for bad bytes
            unreadable += 1
    if unreadable:
        print(f"report: {unreadable} message(s) on {topic} are not readable as "
              f"{bag.topics[topic]}: skipped", file=sys.stderr)
    return out


def law_switches(bag: Bag, node: str = "motion_controller") -> list[tuple[int, str]]:
    """(the event's own stamp ns, law) for each setting of the controller parameter, the
    declaration included: for bags whose monitor messages do not name their law. The stamp
    is the controller's clock when it changed the law (the recorder may receive the event
    seconds later, which once misplaced switches)."""
    if "/parameter_events" not in bag.topics:
        return []
    out = []
    for _, ev in _deserialize(bag, "/parameter_events"):
        if not ev.node.endswith(node):
            continue
        for p in list(ev.changed_parameters) + list(ev.new_parameters):
            if p.name == "controller" and p.value.string_value:
                out.append((stamp_to_ns(ev.stamp), p.value.string_value))
    return sorted(out)


def _diagnostic_values(bag: Bag) -> list[dict[str, str]]:
    """The key/values of each controller status in /diagnostics, in order."""
    if "/diagnostics" not in bag.topics:
        return []
    return [{kv.key: kv.value for kv in st.values}
            for _, d in _deserialize(bag, "/diagnostics") for st in d.status
            if "control loop" in st.name]


def effort_limits(bag: Bag, names: list[str], diag: list[dict[str, str]] | None = None
                  ) -> tuple[np.ndarray | None, str]:
    """(limits (n,) in ``names`` order, where they came from): the controller's diagnostics,
    else the bag's custom_data, else the built-in robot with these joints; (None, why)."""
    for kv in _diagnostic_values(bag) if diag is None else diag:
        if "effort_limit" in kv and kv.get("joints", "").split(",") == names:
            return np.array([float(x) for x in kv["effort_limit"].split(",")]), "diagnostics"
    if "effort_limit" in bag.custom_data:
        return (np.array([float(x) for x in bag.custom_data["effort_limit"].split(",")]),
                "the bag's custom_data")
    from motion_control.core.model import RobotModel
    from motion_control.core.robots import BUILTIN_ROBOTS

    for name, robot in BUILTIN_ROBOTS.items():
        if set(names) <= set(robot.joints):
            model = RobotModel.from_builtin(name, names)
            limit = dict(zip(model.joint_names, model.effort_limit, strict=True))
            return np.array([limit[j] for j in names]), f"the {name} URDF"
    return None, "unknown (no diagnostics, custom_data or known robot)"


@dataclass
class Analysis:
    """What ``report`` computes from a bag: the segments and the series its plots draw."""

    segments: list
    marks: list[tuple[float, str]]  # (sim time, law) at each switch
    names: list[str]  # joint names (command order)
    q: Series  # /joint_states positions in ``names`` order
    ref: Series  # ~/reference q_d
    err: Series  # joint error e (K, n)
    task_err: Series  # task error (K, 6)
    tau: Series  # commands (K, n)
    limit: np.ndarray | None
    limit_source: str

    def __repr__(self) -> str:
        return f"Analysis({len(self.segments)} segments, limits from {self.limit_source})"


def _columns(msgs, names: list[str], field: str = "position") -> Series:
    """Stamps and one field of JointState messages, reordered to ``names``; a message that
    lacks one of them, or whose field has not one finite value per name (a bad publisher's,
    which the controller refused), is left out."""
    t, x = [], []
    for _, m in msgs:
        values = getattr(m, field)
        if set(names) <= set(m.name) and len(values) == len(m.name) and \
                np.all(np.isfinite(values)):
            idx = [list(m.name).index(j) for j in names]
            t.append(_stamp(m))
            x.append(np.asarray(values)[idx])
    return Series(np.array(t), np.array(x) if x else np.empty((0, len(names))))


def _commands(bag: Bag, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sim time (K,), τ (K, n), publish time ns (K,)) of the controller's answers (the
    watchdog's safe commands excluded), from the label naming the state each answers."""
    from motion_control.core.controller import ANSWER_LABEL

    topic = "/effort_controller/commands"
    t, tau, wall = [], [], []
    if topic in bag.topics:
        for raw, m in _deserialize(bag, topic):
            label = m.layout.dim[0].label if m.layout.dim else ""
            if label.startswith(ANSWER_LABEL) and len(m.data) == n:
                t.append(int(label[len(ANSWER_LABEL):]) * 1e-9)
                tau.append(list(m.data))
                wall.append(raw.publish_time)
    return np.array(t), np.array(tau).reshape(-1, n), np.array(wall, dtype=np.int64)


def analyse(bag: Bag) -> Analysis:
    """The segments per law (from the messages' own stamps, sim time) with their statistics,
    and the series the plots use."""
    from motion_control.core.metrics import joint_segment, task_segment

    def load(topic):
        return _deserialize(bag, topic) if topic in bag.topics else []

    refs, errs = load("/motion_controller/reference"), load("/motion_controller/error")
    task_errs, states = load("/motion_controller/task_error"), load("/joint_states")
    if not refs and not task_errs:
        raise BagError(f"{bag.path} has no /motion_controller/reference or task_error "
                       f"messages: nothing to report (topics: {sorted(bag.topics)})")
    diag = _diagnostic_values(bag)
    names = (list(refs[0][1].name) if refs else
             diag[0]["joints"].split(",") if diag and "joints" in diag[0] else
             [j for j in states[0][1].name] if states else [])
    switches = law_switches(bag)
    before = bag.custom_data.get("controller") or next(
        (kv["law"] for kv in diag if "law" in kv), "?")

    def law_of(raw, msg) -> str:
        """The law the controller names in the message, else the last switch before it: by
        sim time when the controller's clock was the sim's (use_sim_time: stamps of days, not
        of decades since 1970), else by wall time against the message's publish time."""
        if msg.header.frame_id:
            return msg.header.frame_id
        law = before
        for stamp_ns, name in switches:
            now = stamp_to_ns(msg.header.stamp) if stamp_ns < SIM_CLOCK_BOUND else \
                raw.publish_time
            if stamp_ns > now:
                break
            law = name
        return law

    # one sample per monitor message: (sim t, law, space, index into its series)
    ref = _columns(refs, names)
    if errs:
        err, joint_msgs = _columns(errs, names), errs
    else:  # e = q_d − q from ~/reference and /joint_states of the same stamp
        qs = _columns(states, names)
        q_at = dict(zip(qs.t.tolist(), qs.x, strict=True))
        joint_msgs = [(r, d) for r, d in refs if _stamp(d) in q_at]
        both = _columns(joint_msgs, names)
        err = Series(both.t, both.x - np.array([q_at[t] for t in both.t.tolist()]
                                               ).reshape(both.x.shape))
    task = _columns(task_errs, ["x", "y", "z", "rx", "ry", "rz"]) if task_errs else \
        Series(np.empty(0), np.empty((0, 6)))
    samples = sorted([(float(err.t[i]), law_of(*joint_msgs[i]), "joint", i)
                      for i in range(len(err.t))] +
                     [(float(task.t[i]), law_of(*task_errs[i]), "task", i)
                      for i in range(len(task.t))])
    t_cmd, tau, wall = _commands(bag, len(names))
    if not len(t_cmd) and refs:  # no commands recorded: τ from ~/reference's effort
        t_cmd, tau = ref.t, _columns(refs, names, "effort").x
        wall = np.array([r.publish_time for r, _ in refs], dtype=np.int64)
    limit, source = effort_limits(bag, names, diag)  # /diagnostics decoded once
    saturated = (np.any(np.abs(tau) >= limit - 1e-9 * np.maximum(limit, 1.0), axis=1)
                 if limit is not None and len(tau) else np.zeros(len(t_cmd), dtype=bool))
    groups: list[list[tuple]] = []
    for s in samples:
        if groups and (groups[-1][-1][1], groups[-1][-1][2]) == (s[1], s[2]):
            groups[-1].append(s)
        else:
            groups.append([s])
    segments, marks = [], []
    for k, g in enumerate(groups):
        t0 = g[0][0]
        t1 = groups[k + 1][0][0] if k + 1 < len(groups) else g[-1][0]
        last = k + 1 == len(groups)
        in_seg = (t_cmd >= t0) & ((t_cmd <= t1) if last else (t_cmd < t1))
        count = int(in_seg.sum())
        span = (wall[in_seg].max() - wall[in_seg].min()) * 1e-9 if count > 1 else float("nan")
        idx = [s[3] for s in g]
        make = joint_segment if g[0][2] == "joint" else task_segment
        series = err if g[0][2] == "joint" else task
        segments.append(make(g[0][1], series.t[idx], series.x[idx],
                             int(saturated[in_seg].sum()), count, span, end=t1))
        if k > 0:
            marks.append((t0, g[0][1]))
    return Analysis(segments, marks, names, _columns(states, names), ref, err, task,
                    Series(t_cmd, tau), limit, source)


#: the figures plot() writes
PLOTS = ("joints.png", "error.png", "torque.png")


def plot(out: Path, a: Analysis) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def switches(ax, label: bool) -> None:
        for t, law in a.marks:
            ax.axvline(t, color="gray", lw=0.8, ls=":")
            if label:
                ax.annotate(law, (t, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                            rotation=90, va="top", ha="right", color="dimgray")

    paths = []
    n = len(a.names)
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        if a.q.x.size:
            ax.plot(a.q.t, a.q.x[:, j], label="q", lw=1.2)
        if a.ref.x.size:
            ax.plot(a.ref.t, a.ref.x[:, j], "--", label="q_d", lw=1.0)
        ax.set_ylabel(f"{a.names[j]}\n[rad]", fontsize=7)
        switches(ax, j == 0)
    axes[0, 0].legend(loc="lower right", fontsize=8)
    axes[-1, 0].set_xlabel("sim time [s]")
    fig.suptitle("joint positions and references (dotted: law switches)")
    fig.tight_layout()
    paths.append(out / PLOTS[0])
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    rows = 2 if a.task_err.x.size else 1
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.6 * rows + 0.6), sharex=True,
                             squeeze=False)
    ax = axes[0, 0]
    if a.err.x.size:
        ax.semilogy(a.err.t, np.maximum(np.linalg.norm(a.err.x, axis=1), 1e-12), lw=1.0)
    ax.set_ylabel("joint laws: ‖q_d − q‖ [rad]", fontsize=8)
    switches(ax, True)
    if rows == 2:
        ax = axes[1, 0]
        ax.semilogy(a.task_err.t, np.maximum(np.linalg.norm(a.task_err.x[:, :3], axis=1),
                                             1e-12), lw=1.0, label="‖e_p‖ [m]")
        ax.semilogy(a.task_err.t, np.maximum(np.linalg.norm(a.task_err.x[:, 3:], axis=1),
                                             1e-12), lw=1.0, label="‖e_R‖ [rad]")
        ax.set_ylabel("task laws", fontsize=8)
        ax.legend(loc="upper right", fontsize=8)
        switches(ax, False)
    axes[-1, 0].set_xlabel("sim time [s]")
    fig.suptitle("tracking error norms")
    fig.tight_layout()
    paths.append(out / PLOTS[1])
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    fig, axes = plt.subplots(n, 1, figsize=(9, 1.6 * n + 1), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        if a.tau.x.size:
            ax.plot(a.tau.t, a.tau.x[:, j], lw=1.0)
        if a.limit is not None:
            ax.axhline(a.limit[j], color="r", ls="--", lw=0.8)
            ax.axhline(-a.limit[j], color="r", ls="--", lw=0.8)
            ax.set_ylim(-1.15 * a.limit[j], 1.15 * a.limit[j])
        ax.set_ylabel(f"τ {a.names[j]}\n[N·m]", fontsize=7)
        switches(ax, j == 0)
    axes[-1, 0].set_xlabel("sim time [s]")
    fig.suptitle(f"commanded torque per joint, each against its own limit (red; from "
                 f"{a.limit_source})")
    fig.tight_layout()
    paths.append(out / PLOTS[2])
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)
    return paths


def make_report(bag_path: str | Path, out: str | Path | None = None) -> tuple[Path, str]:
    """Write the PNGs and report.md for a bag; return the folder and the table."""
    from motion_control.core.metrics import LEGEND, table

    bag = read_bag(bag_path)
    out = Path(out) if out else Path(str(Path(bag_path).resolve()) + "_report")
    out.mkdir(parents=True, exist_ok=True)
    a = analyse(bag)
    try:
        with warnings.catch_warnings():  # numpy's, inside matplotlib, before the error below
            warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
            paths = plot(out, a)
    except OverflowError as exc:  # matplotlib's axes cannot span values near 1e308
        import matplotlib.pyplot as plt

        plt.close("all")
        paths = []
        for name in PLOTS:  # none left from an earlier report in this folder
            (out / name).unlink(missing_ok=True)
        print(f"report: no plots: a value in the bag is too large to plot ({exc}); the table "
              f"is written", file=sys.stderr)
    text = table(a.segments)
    md = [f"# Report for `{bag_path}`", "", text, "", LEGEND,
          f"Effort limits from {a.limit_source}.", ""]
    if bag.truncated:
        md.insert(1, "\n(the bag ends early: its recorder was killed; complete chunks only)")
    md += [f"![{p.stem}]({p.name})" for p in paths]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return out, text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="report", description=help_text(__doc__),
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
    pngs = [name for name in PLOTS if (out / name).is_file()]
    print(f"report: {out}/report.md" + (f", {out}/{', '.join(pngs)}" if pngs else ""))
    return 0


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.report"))
