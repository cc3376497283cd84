"""Controller settings (the ROS parameters of motion_controller) → a validated law. No rclpy.

``build`` takes the whole set of values, so a parameter change is checked as the complete
configuration it would produce: either every value is applied or none is.
"""

from __future__ import annotations

from collections.abc import Generator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from motion_control.core import parameters
from motion_control.core.errors import SettingsError
from motion_control.core.gains import format_vector, make_gains, per_joint
from motion_control.core.laws import ControlLaw, law_class, make_law
from motion_control.core.laws.task_base import (
    TASK_DIM,
    TaskConfig,
    make_nullspace_gains,
    make_task_gains,
)
from motion_control.core.model import Mismatch, RobotModel
from motion_control.core.orientation import make_orientation_error
from motion_control.core.stability import check_loop_steps, law_loops, task_inertia_diagonal

#: Defaults of the law parameters, from their one declaration (core.parameters.LAW). A gain left
#: at 0 is derived from one bandwidth (ω, ζ) and the model at the configuration the law starts
#: from (see ``derive_joint_gains``); every gain set is then checked by the sampled-loop
#: stability check (motion_control.core.stability).
DEFAULTS: dict[str, Any] = parameters.defaults(parameters.LAW)

#: K_i = INTEGRAL_RATIO ω³ (× M̄ for pid): with K_p = ω², K_v = 2ω the polynomial
#: s³ + 2ω s² + ω² s + (4/27) ω³ has a double real root at −ω/3 (and −4ω/3): the largest K_i
#: that keeps every pole real, well inside Routh–Hurwitz's K_i < K_p K_v = 2ω³.
INTEGRAL_RATIO = 4.0 / 27.0
#: pid (model-free) takes a slower integral, K_i = (1/27) ω³ M̄: its coupled modes move more
#: inertia than M̄ (a ratio r = M̄/M_mode < 1 slows them to ω√r), and with (4/27) the panda's
#: slowest mode wound up and diverged in pybullet away from the configuration of the check;
#: (1/27) settled every arm (test_safety).
PID_INTEGRAL_RATIO = 1.0 / 27.0

#: The inverse-dynamics family takes ω, ζ when natural_frequency > 0; the others use kp, kv.
USES_NATURAL_FREQUENCY = {"inverse_dynamics", "approximate_inverse_dynamics",
                          "pid_inverse_dynamics", "task_inverse_dynamics",
                          "se3_inverse_dynamics"}


@dataclass
class Built:
    """What a validated configuration yields: the law, the effort limit vector, the safe
    command, and the facts behind the gains (derived ones, the configuration and period of the
    check) for the log and /diagnostics."""

    law: ControlLaw
    effort_limit: np.ndarray
    stale_command: str
    derived: set[str]  # the gain entries derived, "kp[3]" (mark_derived)
    q: np.ndarray
    period: float
    task: TaskConfig
    method1_rates: str = "analytic"

    def describe(self) -> str:
        """One line: the law and the gains in force, and where derived ones came from."""
        law = self.law
        parts = [f"{law.name}:"]
        if law.space == "task":
            g = law.task.gains
            parts += [f"task.kp {format_vector(g.kp)}", f"task.kv {format_vector(g.kv)}"]
            if np.any(g.ki):
                parts.append(f"task.ki {format_vector(g.ki)}")
        else:
            parts += [f"kp {format_vector(law.kp)}", f"kv {format_vector(law.kv)}"]
            if law.integrates:
                parts.append(f"ki {format_vector(law.ki)}")
        if self.derived:
            parts.append(f"(derived: {', '.join(derived_names(self.derived))})")
        parts.append(f"checked at {self.period * 1e3:g} ms")
        return " ".join(parts)


def reference_configuration(model: RobotModel) -> np.ndarray:
    """The configuration gains are derived at before any state is known: 0 clipped into the
    joint limits (n,)."""
    return np.clip(np.zeros(model.n), model.lower, model.upper)


def derive_joint_gains(name: str, M: np.ndarray, omega: np.ndarray, zeta: np.ndarray
                       ) -> dict[str, np.ndarray]:
    """Default joint gains from one bandwidth (each (n,)).

    Inverse-dynamics family (acceleration gains): K_p = ω², K_v = 2ζω, K_i = (4/27) ω³.
    The others (torque gains): the same scaled by M̄_i = 1/(M(q)⁻¹)_ii, the inertia joint i
    moves when the other joints are free: K_p = ω² M̄, K_v = 2ζω M̄, K_i = (1/27) ω³ M̄. Every
    joint gets the bandwidth ω whatever its inertia (a wrist of 1e-3 kg m² as a shoulder of
    3 kg m²), and since M̄^½ M⁻¹ M̄^½ has a unit diagonal, no coupled mode is faster than n ω
    (with diag M instead, two nearly coaxial joints — the panda's 1 and 3 — make one).
    """
    scale = (np.ones(M.shape[0]) if name in USES_NATURAL_FREQUENCY else
             1.0 / np.diag(np.linalg.inv(M)))
    ratio = INTEGRAL_RATIO if name in USES_NATURAL_FREQUENCY else PID_INTEGRAL_RATIO
    return {"kp": omega**2 * scale, "kv": 2.0 * zeta * omega * scale,
            "ki": ratio * omega**3 * scale}


def _given_or_derived(name: str, value: Any, derived: np.ndarray, n: int,
                      used: set[str]) -> np.ndarray:
    """The gain ``name`` (n,): each entry given, or derived where it is 0 (negative refused)."""
    given = per_joint(name, value, n)
    bad = np.flatnonzero(given < 0)
    if bad.size:
        i = int(bad[0])
        raise SettingsError(f"{name}[{i}] = {given[i]:g} is not positive (0: derived from the "
                            f"bandwidth)")
    mark_derived(used, name, given == 0)
    return np.where(given == 0, derived, given)


def mark_derived(used: set[str], name: str, where: np.ndarray) -> None:
    """Record in ``used`` each entry ``name[i]`` of gain ``name`` derived (``where``, bool
    (n,)), so a refusal tells a derived entry from a given one of the same gain."""
    used.update(f"{name}[{i}]" for i in np.flatnonzero(where))


def derived_names(used: set[str]) -> list[str]:
    """The gains with an entry in ``used`` (``mark_derived``), sorted: ``kp[3]`` → ``kp``."""
    return sorted({x.split("[", 1)[0] for x in used})


def forget_derived(used: set[str], name: str) -> None:
    """Drop the entries of gain ``name`` from ``used`` (a gain the law does not use)."""
    used.difference_update({x for x in used if x.startswith(f"{name}[")})


def build(model: RobotModel, values: Mapping[str, Any], q: np.ndarray | None = None,
          period: float | None = None) -> Built:
    """Validate ``values`` (DEFAULTS overridden) as a whole and build the law they describe:
    ``build_steps`` run to the end (see there)."""
    return run_steps(build_steps(model, values, q, period))


def run_steps(steps: Generator[None, None, Any]) -> Any:
    """Every step of a stepped computation at once (build_steps,
    ControllerCore.accept_steps): what it returns."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def build_steps(model: RobotModel, values: Mapping[str, Any], q: np.ndarray | None = None,
                period: float | None = None) -> Generator[None, None, Built]:
    """Validate ``values`` (DEFAULTS overridden) as a whole and build the law they describe, in
    steps: a generator that yields between the parts of the work (the validation, the gains,
    the task settings, the law, the loops to check, each spectral radius of each loop) and
    returns the Built. The controller runs one step per period in the slack after a command, so a
    switch never holds the loop for the whole build (``build`` runs them all at once).

    Gains left at 0 are derived at the configuration q (n,) (default: reference_configuration);
    when q is given (the arm's configuration is known), the law's sampled closed loop,
    linearised at q, is checked at ``period`` s (default: loop_period) with
    ``stability_margin``: a configuration the arm is not in proves nothing, so the controller
    checks at its first state and on every change after it. Raises a MotionControlError naming
    what to change.

    Everything is computed on a ``pin.Data`` of the law's own (RobotModel.with_own_data), never
    on ``model.data``: the steps of a build run between the steps of the law in force.
    """
    model = model.with_own_data()
    check = q is not None
    v = {**DEFAULTS, **values}
    name = v["controller"]
    if isinstance(name, str):
        law_class(name)  # UnknownLawError with the list of names
    parameters.check_all(parameters.LAW, v)  # types, ranges and choices, as declared
    yield
    n = model.n
    q = reference_configuration(model) if q is None else np.asarray(q, dtype=float)
    margin = float(v["stability_margin"])
    if margin != 0 and margin < 1:
        raise SettingsError(f"stability_margin must be >= 1 (0: no check), got {margin:g}")
    nominal = float(v["loop_period"])
    period = nominal if period is None else max(nominal, period)
    omega_v = v["natural_frequency"]
    zeta_v = v["damping_ratio"]
    # checked whatever the law, so a later switch cannot fail on them
    make_gains(n, natural_frequency=omega_v, damping_ratio=zeta_v)
    omega = per_joint("natural_frequency", omega_v, n)
    zeta = per_joint("damping_ratio", zeta_v, n)
    derived: set[str] = set()
    yield
    if np.all(omega > 0):  # make_gains above refused a mix of 0 and positive ω
        d = derive_joint_gains(name, model.mass_matrix(q), omega, zeta)
    else:  # ω = 0 on every joint: kp, kv (and ki) must be given
        d = {k: np.zeros(n) for k in ("kp", "kv", "ki")}
    use_omega = name in USES_NATURAL_FREQUENCY and np.all(omega > 0)
    # every gain given is checked, also those the ω, ζ form replaces: nothing invalid is kept
    gains = {k: _given_or_derived(k, v[k], d[k], n, derived) for k in ("kp", "kv", "ki")}
    if use_omega:
        gains["kp"], gains["kv"] = d["kp"], d["kv"]
        for k in ("kp", "kv"):
            mark_derived(derived, k, np.ones(n, dtype=bool))
    if name not in ("pid", "pid_inverse_dynamics"):
        forget_derived(derived, "ki")
    gains = make_gains(n, kp=gains["kp"], kv=gains["kv"], ki=gains["ki"],
                       damping_ratio=zeta_v,
                       integral_limit=v["integral_limit"])
    yield
    limit_value = v["effort_limit"]
    if np.size(limit_value) == 1 and float(np.ravel(limit_value)[0]) == 0:
        limit = model.effort_limit.copy()
    else:
        limit = per_joint("effort_limit", limit_value, n)
        if (limit <= 0).any():
            raise SettingsError(f"effort_limit must be positive (0 alone: the URDF's), got "
                                f"{limit.tolist()}")
    mismatch = Mismatch(
        mass_scale=float(v["approximate.mass_scale"]),
        payload_mass=float(v["approximate.payload_mass"]),
        payload_link=v["approximate.payload_link"],
        drop_coriolis=v["approximate.drop_coriolis"],
    )
    yield
    task = yield from task_config_steps(model, v, name, q, derived)
    yield
    law = make_law(name, model, gains, mismatch=mismatch, task=task)
    if margin and check:
        yield
        for loop in law_loops(law, q, derived):
            yield from check_loop_steps(loop, period, margin, name)
        yield  # the last step only applies the law
    return Built(law, limit, v["stale_command"], derived, q.copy(), period, task,
                 v["task.method1_rates"])


def task_config_steps(model: RobotModel, v: Mapping[str, Any], name: str,
                      q: np.ndarray | None = None, derived: set[str] | None = None
                      ) -> Generator[None, None, TaskConfig]:
    """The task-space settings, validated whatever the law (a later switch cannot fail), in
    steps as build_steps (a generator: each part ~0.1–0.2 ms in-process, 0.43–0.57 ms whole).

    task.kp, task.kv entries left at 0 are derived: for the task inverse-dynamics laws
    K_p = ω², K_v = 2ζω; for task_pd_gravity K_p = ω² Λ̄, K_v = 2ζω Λ̄ with
    Λ̄_i = 1/(J_a M⁻¹ J_aᵀ)_ii at q, the inertia task axis i moves when the others are free
    (kg, kg m²; finite at singularities); for a joint law, which uses none, K_p = ω², K_v = 2ζω.
    """
    q = reference_configuration(model) if q is None else q
    derived = set() if derived is None else derived
    frame = v["task_frame"] or model.default_task_frame
    model.frame_id(frame)  # ModelError naming the frames
    method = v["task.euler_method"]
    orientation = make_orientation_error(v["orientation_error"], method, v["task.error_frame"])
    omega_v = v["task.natural_frequency"]
    zeta_v = v["task.damping_ratio"]
    make_task_gains(natural_frequency=omega_v, damping_ratio=zeta_v)
    omega = per_joint("task.natural_frequency", omega_v, TASK_DIM)
    zeta = per_joint("task.damping_ratio", zeta_v, TASK_DIM)
    yield
    use_omega = name in USES_NATURAL_FREQUENCY and np.all(omega > 0)
    # fewer than 6 joints: no task law can run anyway; a joint law uses no task gain (a switch
    # to a task law derives them again, at the configuration of the switch)
    if use_omega or model.n < TASK_DIM or law_class(name).space != "task":
        dkp, dkv = omega**2, 2.0 * zeta * omega
    else:
        lam = task_inertia_diagonal(model, frame, orientation, q)
        dkp, dkv = omega**2 * lam, 2.0 * zeta * omega * lam
    yield
    tkp = _given_or_derived("task.kp", v["task.kp"], dkp, TASK_DIM, derived)
    tkv = _given_or_derived("task.kv", v["task.kv"], dkv, TASK_DIM, derived)
    if use_omega:
        tkp, tkv = dkp, dkv
        for k in ("task.kp", "task.kv"):
            mark_derived(derived, k, np.ones(TASK_DIM, dtype=bool))
    gains = make_task_gains(
        kp=tkp, kv=tkv, ki=v["task.ki"], damping_ratio=zeta_v,
        integral_limit=v["task.integral_limit"])
    yield
    n = model.n
    nkp, nkv = make_nullspace_gains(v["task.nullspace_kp"],
                                    v["task.nullspace_kv"], n)
    posture_value = v["task.posture"]
    posture = None
    if np.size(posture_value):
        posture = per_joint("task.posture", posture_value, n)
        if np.size(posture_value) != n:
            raise SettingsError(f"task.posture needs {n} joint positions, got {posture_value!r}")
    damping = float(v["task.damping"])
    threshold = float(v["task.manipulability_threshold"])
    return TaskConfig(frame, gains, orientation, nkp, nkv, posture, damping, threshold)
