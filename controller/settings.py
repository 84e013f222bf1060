"""Parameters of the prioritized whole-body IK (paper sec. II-C and eq. 29).

Gains are the paper's, per ``gain_period_s`` = 5 ms (its 200 Hz tick): a task's desired change
in one 5 ms tick is gain x error (so K_com = 0.3 removes 30 % of the COM error per 5 ms). A
controller ticking at another period dt uses the gain that removes the same share of the error
per second, k(dt) = 1 - (1 - k)^(dt / gain_period_s) (:meth:`IKSettings.tick_gain`), and the
residual-proportional dampings follow the task error rather than the per-tick command, so a
100 Hz or 500 Hz robot needs no retuning; at 200 Hz every number is the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class IKSettings:
    """Gains, step, damping and thresholds of :mod:`controller.whole_body`.

    Attributes:
        k_cf: K_cf of eq. 12 (dimensionless, per ``gain_period_s``); the paper's 0.2.
        k_com: K_com of eq. 15 (per ``gain_period_s``); the paper's 0.3.
        k_feet: K_f of eq. 16 (per ``gain_period_s``); the paper's 0.3.
        k_ca: K_ca of eq. 17 (per ``gain_period_s``); the paper's 0.5.
        k_theta: K_theta of eq. 29 (per ``gain_period_s``); 0.3 like the other primary gains, as
            the paper gives no value.
        dt: control period, s: the period at which the robot publishes its states (200 Hz by
            default, the paper's); the model's time base is sampled at that rate.
        gain_period_s: the period the gains, ``collision_damper_gain`` and the dampings' mu are
            given for, s: 5 ms, the paper's tick (module docstring).
        damping_primary: floor of stage 1's damping eps_1 (m^2/rad^2); 1e-6 keeps joint steps
            below |r_1| / (2 sqrt(eps_1)) = 500 |r_1| rad per m at singular feet/COM/collision
            Jacobians and biases a well-conditioned (s ~ 0.1..1 m/rad) task by < 1e-4.
        damping_secondary: floor of stage 2's damping eps_2 (per rad^2 for the mesh's
            dimensionless c_cf, 1 for the posture task's rad); 1e-4 biases the unit-Jacobian
            posture task by 1e-4 and keeps stage 2 well posed in the directions its task does
            not see (ADMM stalls on flatter ones).
        lm_damping_primary: mu of the primary tasks (m/rad^2): eps_1 = floor + mu |r_1|. At a
            target out of reach the fixed point is stable only if eps > |r| L / 2, L the
            task's curvature (~ the lever arm, m); mu = 1 m covers lever arms up to 2 m and
            costs < 1 % of the response of a task with s >= 0.3 m/rad at |r| = 1 mm/tick.
        lm_damping_mesh: mu of the mesh task (per rad^2): eps_2 = floor + mu K_cf c_cf. With
            one row stage 2 is the damped Newton step dq = K_cf c_cf J / (|J|^2 + eps_2) along
            J_cf. Undamped, eq. 12 asks for ~0.1 rad per tick (every joint at its speed
            limit) because c_cf plateaus well above 0, and it chatters where J_cf vanishes
            (Fig. 2). The box model has |J_cf|^2 ~ 2e2..4e3 at c_cf ~ 2..8; mu = 125 (eps_2 ~
            100 at c_cf = 4) gave the lowest mean c_cf of mu in {30, 60, 125, 250, 500} over a
            5.5 s HRP-4 box reproduction (3.26), a mean step of 0.02 rad/tick instead of 0.04
            (mu = 30), and feet sampling points within 0.13 mm instead of 0.31 mm.
        mesh_form: ``residual`` (default: one row per edge, Gauss-Newton on c_cf; converges
            without chattering where c_cf's minimum is above zero) or ``gradient`` (the paper's
            scalar eq. 11-12, damped by ``lm_damping_mesh``).
        lm_damping_mesh_residual: mu of the residual mesh task: eps_2 = floor + mu |r_2|. Over
            the 5.75 s HRP-4 box reproduction, mu = 10 gave mean c_cf 3.04 and a 3.0 rad/s peak
            joint speed, against 2.95 / 17 rad/s (mu = 0), 2.96 / 4.1 (mu = 1) and the gradient
            form's 3.34 / 5.5 (it sits at CHEST_P's speed limit, alternating sign every tick).
        d_min: collision threshold d^min of eq. 17, m beyond the cylinders' radii; 3 cm is ~9
            ticks of a forearm at its top speed (2.7 rad/s x 0.25 m x 5 ms = 3.4 mm per tick),
            while K_ca halves a violation per tick.
        d_min_contact: d^min (m) of the ``robot.contact_pairs`` (hand on its thigh, palm on
            palm), whose contact the demonstration asks for: 5 mm lets a palm rest on the lap
            (with HRP-4's tight hand capsules the real shapes stay 5-8 mm apart) while keeping
            a margin for the linearisation error of one tick; the damper still forbids contact.
        d_min_environment: d^min (m) of the environment-collision task (hands and forearms vs
            static boxes such as a table; only with obstacles, an extension beyond the paper;
            None = ``d_min``). 1 cm: the box task works at the table (the hands hold the box's
            base), and an active eq.-17 row is an equality of the primary that takes the hand's
            motion along the normal from the mesh;
            with 3 cm it activated at the grasp and flipped the box's release in the physics run
            with the box 5 cm closer (511 limit violations, feet slid 6.5 cm), with 1 cm or 5 mm
            all five measured offsets ran without violations (measured with ``collision_form=
            "equality"``; with the default inequality form 1 cm keeps all five clean too).
        d_min_object: d^min (m) between the hands and the object before it is held (physics
            runs: the object guard, an extension beyond the paper; see
            ``MeshIKController(guard_object=True)``). 0: the palms may touch the box, which is
            how the grasp starts, but not push it; the hand arriving first used to shove the
            box 4-11 cm back and turn it 17-21 degrees before the other hand got there.
        collision_form: how eq. 17 enters eq. 10 (:mod:`controller.tasks.distance_rows`):
            ``inequality`` (default): one hard bound continuous in the distance, J_i dq >= K_ca
            (d^min - d_i) inside d^min and >= -xi (d_i - d^min) within the influence distance;
            ``equality``: the paper's eq. 17 rows in the primary task plus a damper that only
            forbids contact. Equality rows switching on and off at d^min chattered: on the clap
            the arms' joints reversed at > 1 rad/s 172 times, 99th-percentile acceleration 1105
            rad/s^2, peak 5.5 rad/s; the inequality form 0 times, 166 rad/s^2, 2.9 rad/s, at the
            same c_cf (1.14 vs 1.13) and with no self-collision.
        collision_influence: pairs closer than this (m, surface distance) get the hard
            velocity-damper inequality J_i dq >= -xi d_i in both stages (how inequalities enter
            eq. 10: as hard rows, since eq. 17 alone only acts once a pair is inside d_min and a
            fast secondary can cross that band within a tick); 10 cm is ~3 ticks of a hand at
            6 m/s relative speed.
        collision_damper_gain: xi, the largest fraction of a pair's gap that may close in one 5 ms
            tick; 0.2 slows an approach geometrically and never reaches contact.
        rank_tolerance: singular values of J_1 below this (m/rad, times max(1, s_max)) count
            as zero: those directions are free for stage 2. 1e-6: moving 0.1 rad along such a
            direction changes the primary by < 0.1 um, and it stays far above the round-off
            (~1e-8 s_max) of the eigen-decomposition that finds them.
        qp_solver: the QP backend of both stages (:mod:`controller.qp`): ``daqp`` (default; a dense
            active-set solver: exact, warm started by the working set, 3.5x faster than OSQP on
            the box's ticks, measured side by side) or ``osqp`` (ADMM, the first solver).
        tick_budget_s: the one time budget of a tick's IK, s (:mod:`controller.solve_ik`: stage 2
            is skipped once it is spent, and each stage's time limit is what is left); 3 ms is the
            5 ms period less the bridge's step reserve (1.5 ms) and the wire's round trip (0.5 ms).
            A lockstep run (:func:`controller.solve_ik.lockstep_clock`) never spends it.
        daqp_max_iter: DAQP's iteration cap per stage; a warm-started tick takes 1-11
            (box, HRP-4), a cold start some 40, and each iteration costs a few microseconds.
        osqp_eps: OSQP's absolute and relative tolerances. Polishing returns the exact
            active-set solution (equal to the pinv reference to ~1e-12), so ADMM only needs to
            find the active set: 1e-6 does within ~100 iterations where 1e-9 sometimes needs
            thousands (hitting ``osqp_max_iter``). Collision bounds sitting at their margin
            (the inequality form) are degenerate and needed up to ~1000 at 1e-6; 1e-5, with the
            inequalities tightened by 2 x eps for the QP (``controller.qp.osqp_stages.TIGHTENING``), measured side
            by side over 600 box ticks: joint baseline p95 3.7 vs 5.5 ms, worst 4.4 vs 11.8 ms,
            mesh p95 2.8 vs 3.3 ms; over five reproductions no solver failure and c_cf within
            0.005 of 1e-6's.
        osqp_max_iter: ADMM iterations before a stage is reported failed (warm started,
            a tick typically needs tens).
    """

    k_cf: float = 0.2
    k_com: float = 0.3
    k_feet: float = 0.3
    k_ca: float = 0.5
    k_theta: float = 0.3
    dt: float = 0.005
    gain_period_s: float = 0.005
    damping_primary: float = 1e-6
    damping_secondary: float = 1e-4
    lm_damping_primary: float = 1.0
    lm_damping_mesh: float = 125.0
    mesh_form: str = "residual"
    lm_damping_mesh_residual: float = 10.0
    d_min: float = 0.03
    d_min_contact: float = 0.005
    d_min_environment: float | None = 0.01
    d_min_object: float = 0.0
    collision_form: str = "inequality"
    collision_influence: float = 0.10
    collision_damper_gain: float = 0.2
    rank_tolerance: float = 1e-6
    qp_solver: str = "daqp"
    tick_budget_s: float = 0.003
    daqp_max_iter: int = 200
    osqp_eps: float = 1e-5
    osqp_max_iter: int = 4000

    def __post_init__(self):
        for name in ("k_cf", "k_com", "k_feet", "k_ca", "k_theta"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"IKSettings.{name} is a gain per {self.gain_period_s * 1e3:g} ms in [0, 1], got {value}")
        if not self.dt > 0:
            raise ValueError(f"IKSettings.dt must be > 0, got {self.dt}")
        if not self.gain_period_s > 0:
            raise ValueError(f"IKSettings.gain_period_s must be > 0, got {self.gain_period_s}")
        if not (self.damping_primary >= 0 and self.damping_secondary >= 0
                and self.lm_damping_primary >= 0 and self.lm_damping_mesh >= 0):
            raise ValueError("IKSettings damping must be >= 0")
        for name in ("lm_damping_mesh_residual", "collision_influence", "rank_tolerance", "osqp_eps"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"IKSettings.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.collision_damper_gain <= 1:
            raise ValueError(f"IKSettings.collision_damper_gain is a fraction per gain period in (0, 1], "
                             f"got {self.collision_damper_gain}")
        if self.collision_form not in ("inequality", "equality"):
            raise ValueError(f"IKSettings.collision_form must be 'inequality' or 'equality', got {self.collision_form!r}")
        if self.qp_solver not in ("daqp", "osqp"):
            raise ValueError(f"IKSettings.qp_solver must be 'daqp' or 'osqp', got {self.qp_solver!r}")
        if not self.tick_budget_s > 0:
            raise ValueError(f"IKSettings.tick_budget_s must be > 0, got {self.tick_budget_s}")
        for name in ("daqp_max_iter", "osqp_max_iter"):
            if not getattr(self, name) >= 1:
                raise ValueError(f"IKSettings.{name} must be >= 1, got {getattr(self, name)}")
        if self.mesh_form not in ("residual", "gradient"):
            raise ValueError(f"IKSettings.mesh_form must be 'residual' or 'gradient', got {self.mesh_form!r}")
        if not self.d_min >= 0:
            raise ValueError(f"IKSettings.d_min must be >= 0, got {self.d_min}")
        if self.d_min_environment is not None and not 0 <= self.d_min_environment <= self.collision_influence:
            raise ValueError(f"IKSettings.d_min_environment must be in [0, collision_influence], "
                             f"got {self.d_min_environment}")
        if not 0 <= self.d_min_object <= self.collision_influence:
            raise ValueError(f"IKSettings.d_min_object must be in [0, collision_influence], got {self.d_min_object}")
        if not 0 <= self.d_min_contact <= self.d_min:
            raise ValueError(f"IKSettings.d_min_contact must be in [0, d_min], got {self.d_min_contact}")

    def tick_gain(self, gain: float) -> float:
        """The share of an error to remove in one tick of ``dt`` for a gain given per
        ``gain_period_s``: the same decay per second, 1 - (1 - k)^(dt / gain_period_s)
        (exactly k at the gain's own period)."""
        if self.dt == self.gain_period_s:
            return float(gain)
        return float(1.0 - (1.0 - gain) ** (self.dt / self.gain_period_s))

    def damping_scale(self, gain: float) -> float:
        """k / k(dt): a residual-proportional damping mu |r| with r = k(dt) e, times this, is
        mu k |e|, the same at every rate (1 at the gain's own period)."""
        tick = self.tick_gain(gain)
        return float(gain) / tick if tick > 0 else 1.0
