"""The lecture's claims, law by law: run each closed-loop case in pybullet (iiwa, 1 kHz) and
print the table claim | test that asserts it | figure measured now.

    python bench/seed_claims.py            # ~20 s; prints the README's table

The tests assert bounds on these physics; this script prints the figures themselves, so the
README's numbers are re-measurable rather than typed in.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from motion_control.core import settings
from motion_control.core.errors import GainError
from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.loop import ControlLoop
from motion_control.core.model import Mismatch, RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from sim_bridge.closed_loop import constant, inertia_scaled_gains, run_task, simulate, sinusoid
from sim_bridge.world import World, WorldConfig

IIWA = RobotModel.from_builtin("iiwa")
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)
MOVING = sinusoid(Q0, np.array([0.3, 0.2, 0.3, 0.25, 0.4, 0.4, 0.5]), 0.5)


def pd_gains(omega: float, **kw):
    return inertia_scaled_gains(IIWA, Q0, omega, **kw)


def sim(name, reference, duration, q=Q0, **kw):
    return simulate(IIWA, name, reference, duration, q, **kw)


def pd() -> str:
    errs, residual = [], 0.0
    for omega in (20.0, 40.0):
        g = pd_gains(omega)
        r = sim("pd", constant(Q0), 3.0, gains=g)
        errs.append(np.abs(r.e[-1]).max())
        residual = max(residual, np.abs(g.kp * r.e[-1] - IIWA.gravity(r.q[-1])).max())
    return (f"‖e‖∞ {errs[0]:.4f} rad at ω 20 → {errs[1]:.4f} at ω 40 (K_p × 4: ÷ "
            f"{errs[0] / errs[1]:.2f}); K_p e = g(q) to {residual:.1e} N·m")


def pid() -> str:
    m = np.diag(IIWA.mass_matrix(Q0))
    r_pd = sim("pd", constant(Q0), 5.0, gains=pd_gains(20.0))
    r = sim("pid", constant(Q0), 5.0, gains=pd_gains(20.0, ki=0.3 * 20.0**3 * m))
    return (f"final ‖e‖∞ {np.abs(r.e[-1]).max():.1e} rad (pd: {np.abs(r_pd.e[-1]).max():.4f})")


def pd_gravity() -> str:
    reg = sim("pd_gravity", constant(Q0), 3.0, q=Q0 + 0.1, gains=pd_gains(20.0))
    trk = sim("pd_gravity", MOVING, 4.0, gains=pd_gains(20.0))
    return (f"regulation from 0.1 rad: {np.abs(reg.e[-1]).max():.1e} rad after 3 s; tracking "
            f"0.5 Hz: max ‖e‖∞ {np.abs(trk.e[-2000:]).max():.4f} rad over the last period")


def feedforward_and_plus() -> str:
    out = []
    for name in ("pd_feedforward", "pd_plus"):
        res = {dt: np.abs(sim(name, MOVING, 4.0, q=Q0 + 0.05, dt=dt, gains=pd_gains(20.0))
                          .e[-int(1 / dt):]).max() for dt in (1e-3, 5e-4)}
        out.append(f"{name} {res[1e-3]:.1e} rad (dt 1 ms) → {res[5e-4]:.1e} (0.5 ms)")
    return "; ".join(out) + ": the O(dt) floor of a sampled loop, e → 0 as dt → 0"


def lyapunov() -> str:
    g = pd_gains(20.0)
    r = sim("pd_plus", MOVING, 3.0, q=Q0 + 0.05, v=np.full(7, 0.2), gains=g)
    V = np.array([0.5 * ed @ IIWA.mass_matrix(q) @ ed + 0.5 * e @ (g.kp * e)
                  for e, ed, q in zip(r.e, r.e_dot, r.q, strict=True)])
    return (f"largest step increase of V {np.diff(V).max() / V[0]:.1e} × V(0) (sampling); "
            f"V(3 s) = {V[-1] / V[0]:.1e} × V(0)")


def inverse_dynamics() -> str:
    omega = 10.0
    e0 = np.array([0.1, -0.08, 0.1, 0.12, -0.1, 0.1, 0.15])
    ed0 = np.array([0.0, 0.2, -0.1, 0.0, 0.3, 0.0, -0.2])
    q_d0, v_d0, _ = MOVING(0.0)
    r = sim("inverse_dynamics", MOVING, 2.0, q=q_d0 - e0, v=v_d0 - ed0,
            gains=make_gains(7, natural_frequency=omega))
    t = r.t[:, None]
    analytic = (e0 + (ed0 + omega * e0) * t) * np.exp(-omega * t)
    return (f"max ‖e_sim − e_analytic‖∞ = {np.abs(r.e - analytic).max() / np.abs(e0).max():.2%}"
            f" of ‖e₀‖∞ (the 1 ms hold: O(ω dt) = 1 %)")


def approximate() -> str:
    errs = []
    for omega in (10.0, 20.0, 40.0):
        r = sim("approximate_inverse_dynamics", MOVING, 4.0,
                gains=make_gains(7, natural_frequency=omega),
                mismatch=Mismatch(mass_scale=0.8, drop_coriolis=True), payload_mass=1.0,
                payload_link="lbr_iiwa_link_7")
        errs.append(np.abs(r.e[-2000:]).max())
    return ("1 kg unmodelled payload, M̂ = 0.8 M, no C: max ‖e‖∞ "
            + " → ".join(f"{e:.4f}" for e in errs) + " rad at ω 10, 20, 40")


def pid_inverse_dynamics() -> str:
    tau_d = np.array([2.0, 2.0, 1.0, 1.0, 0.1, 0.1, 0.01])
    r_id = sim("inverse_dynamics", constant(Q0), 5.0, gains=make_gains(7, natural_frequency=10.0),
               disturbance=tau_d)
    r = sim("pid_inverse_dynamics", constant(Q0), 5.0,
            gains=make_gains(7, natural_frequency=10.0, ki=300.0), disturbance=tau_d)
    try:
        make_law("pid_inverse_dynamics", IIWA, make_gains(7, natural_frequency=10.0,
                                                          ki=2000.0))
        refused = "NOT refused"
    except GainError:
        refused = "K_i = K_p K_v refused"
    return (f"constant τ_dist: final ‖e‖∞ {np.abs(r.e[-1]).max():.1e} rad (inverse_dynamics: "
            f"{np.abs(r_id.e[-1]).max():.4f}); {refused}")


def task_laws() -> str:
    out = []
    frame = BUILTIN_ROBOTS["iiwa"].task_frame
    for name in ("task_pd_gravity", "task_inverse_dynamics", "se3_inverse_dynamics"):
        law = settings.build(IIWA, {"controller": name}, q=Q0).law  # the defaults, checked
        T0 = IIWA.frame_placement(Q0, frame)
        T_d = T0 * pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, np.radians(20)),
                           np.array([0.1, 0.0, 0.05]))
        z = np.zeros(6)
        with World(WorldConfig(str(builtin_urdf_path("iiwa")), initial_positions=list(Q0))) as w:
            r = run_task(w, ControlLoop(law), lambda t, T_d=T_d, z=z: (T_d, z, z), 5.0)
        out.append(f"{name} {r.position_error[-1] * 1e3:.2g} mm")
    return "default gains, a pose 112 mm and 20° away, after 5 s: " + ", ".join(out)


def pendulum() -> str:
    model = RobotModel.from_builtin("pendulum")
    worst = 0.0
    rng = np.random.default_rng(0)
    for _ in range(50):
        q, v, a = rng.uniform(-2, 2, 3)
        tau = model.inverse_dynamics(np.array([q]), np.array([v]), np.array([a]))[0]
        worst = max(worst, abs(tau - (a + 9.81 * np.sin(q))))
    return f"rnea vs m l² θ̈ + m g l sin θ: max difference {worst:.1e} N·m over 50 states"


CLAIMS = [
    ("pd", "bounded error; a steady gravity error that shrinks as K_p grows",
     "test_closed_loop::test_pd_leaves_the_gravity_error_which_shrinks_as_kp_grows", pd),
    ("pid", "the gravity error removed", "test_closed_loop::test_pid_removes_the_gravity_error",
     pid),
    ("pd_gravity", "exact regulation; bounded, non-zero tracking error",
     "test_closed_loop::test_pd_gravity_regulates_exactly, …_tracking_error_is_bounded_not_zero",
     pd_gravity),
    ("pd_feedforward, pd_plus", "asymptotic tracking",
     "test_closed_loop::test_asymptotic_tracking", feedforward_and_plus),
    ("pd_plus", "V = ½ėᵀMė + ½eᵀK_pe never increases",
     "test_closed_loop::test_pd_plus_lyapunov_function_never_increases", lyapunov),
    ("inverse_dynamics", "e(t) solves ë + K_v ė + K_p e = 0",
     "test_closed_loop::test_inverse_dynamics_error_follows_the_analytic_solution",
     inverse_dynamics),
    ("approximate_inverse_dynamics", "error small, shrinking as the gains grow",
     "test_closed_loop::test_approximate_inverse_dynamics_with_unknown_payload", approximate),
    ("pid_inverse_dynamics", "no steady error under a constant disturbance; Routh–Hurwitz",
     "test_closed_loop::test_pid_inverse_dynamics_rejects_a_constant_disturbance",
     pid_inverse_dynamics),
    ("task laws", "the end-effector pose converges",
     "test_task_laws::test_each_task_law_regulates_to_a_pose_137_mm_and_22_degrees_away",
     task_laws),
    ("pendulum", "m l² θ̈ + m g l sin θ = τ",
     "test_pendulum::test_model_terms, …_each_model_based_law_is_the_closed_form", pendulum),
]


def main() -> int:
    t0 = time.monotonic()
    print("| law | the lecture claims | asserted by | measured (iiwa in pybullet, 1 kHz) |")
    print("|---|---|---|---|")
    for law, claim, test, measure in CLAIMS:
        print(f"| {law} | {claim} | `{test}` | {measure()} |", flush=True)
    print(f"\n({time.monotonic() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
