#!/usr/bin/env python3
"""A follower brain in Python: one vehicle of an Echelon swarm, tracked by the Rust plant.

It joins a swarm as the brain of vehicle ``--vehicle`` (in place of ``follower-proc``), over
the same shared memory, with the same per-frame protocol as the Rust brains
(``runtime/src/brain.rs``):

- it claims ``brain.<vehicle>`` and records its node before it creates a publisher (the plant
  takes commands only from the claim holder's node), subscribes to everything first and opens
  its command publisher last (a lockstep plant starts the clock once its command topic has a
  publisher);
- for every clock tick ``k`` on ``<swarm>/mocap/frame`` it reads its own pose of frame ``k``,
  its leader's pose of frame ``k``, its leader's newest status of a frame before ``k``, its own
  truth (the gyro: unused by the body-rate law below), and publishes its status, its reference
  and its command for frame ``k``, in that order.

Its status carries what a leader's trigger (35) and a Rust follower of this vehicle need
(``has_start``, ``start_position_ned_m``, ``start_heading_rad``, ``heading_rad``, the
``formation_started`` echo, ``role = follower``, ``state``), so that a Rust ``follower-proc``
can follow it: a cascade through Python.

What it computes (each a port of the Rust code named, in numpy):

1. **Leader estimate** (``shared/core/src/estimator.rs``, ``Kalman``): a constant-acceleration
   Kalman filter per axis driven by white jerk, ``x = [p v a]``, ``F = [[1 dt dt²/2] [0 1 dt]
   [0 0 1]]``, ``Q = q [[dt⁵/20 dt⁴/8 dt³/6] [dt⁴/8 dt³/3 dt²/2] [dt³/6 dt²/2 dt]]``, position
   measured with variance ``σ²``; ready once the velocity and acceleration variances are within
   1.5x of the steady state. ``σ`` and ``√q`` are the scenario's ``kalman`` estimator's; for a
   ``moving_average`` or ``savitzky_golay`` estimator it uses the Kalman filter with the motion
   capture's position σ (and says so). With the full-state motion capture (Section 3.3) the
   leader's measured velocity and acceleration are used as they are.
2. **The generator of Section 2** (``generator.rs``, ``virtual_vehicle.rs``), the paper's law
   (20) with its integral term (17) and the vertical law (34), integrated with classical RK4 in
   ``substeps`` sub-steps per frame, the leader's motion extrapolated at constant acceleration
   over the step::

       e₁ = Rᵀ(p_L - p_F) - d                                 (7)
       ė₁ = -S(r)(e₁ + d) + Rᵀṗ_L - [u 0]ᵀ                    (8)
       e₂ = σ(e₁) + (1/k₁)(-S(r)d + Rᵀṗ_L - [u 0]ᵀ)           (12)
       δ = -S(r)Rᵀṗ_L + Rᵀp̈_L,   Γ = [1 -d_y; 0 d_x]          (15)
       ξ̇ = e₂                                                 (17)
       [T τ]ᵀ = Γ⁻¹(δ + k₁σ̇(e₁) + k₁k₂e₂ + k₁k₃ξ)              (20)
       p̈_Fz = σ_K(p̈_Lz) + σ_K(k_z1 e_z + k_z2 ė_z),  e_z = p_Lz - p_Fz - d_z   (33), (34)

   with the virtual vehicle ψ̇ = r, ṗ_F = R[u 0]ᵀ, u̇ = T, ṙ = τ (1), (3)-(6), σ_K(s) = K
   tanh(s/K). Initialised as Section 2.6 says: at zero error and ψ_r(0) = 0 with respect to the
   leader's announced initial reference (``p_F = p_L(0) - R(ψ_L(0)) d``, at rest, ξ = 0), off
   until the leader's status says the trigger (35) fired. Its reference for the tracking law is
   the virtual vehicle's position, velocity R[u 0]ᵀ, acceleration R[T ur]ᵀ and jerk
   R[-ur² 2Tr + uτ]ᵀ (the inputs' rates taken as zero, as the Rust generator does).
3. **Own state** (``own_state.rs``): a Kalman filter per axis on ṗ = v, v̇ = a + w, driven by
   the acceleration of its last command, a = -(T/m) r₃ + g u₃ (none on the floor), corrected by
   the measured position (and velocity with the full-state model).
4. **Tracking, body-rate variant of Section 4** (``tracking.rs``): e₁ = p - p_d, e₂ = v - ṗ_d,
   s = k₁e₁ + k₂e₂, u* = -σ(s), f = g u₃ - p̈_d - u* with f_z ≥ f_min, T_d = m‖f‖,
   r₃d = f/‖f‖, T = T_d r₃dᵀr₃, ṙ₃d = Π⊥ḟ/‖f‖, ω_cmd = Rᵀ(r₃d × ṙ₃d) + k₃ S(u₃)Rᵀr₃d with its
   z part zeroed and its norm clipped to ``max_body_rate_radps``; sent as ``ThrustBodyRates``
   (thrust T in N along -z_B, body rates in rad/s). Only body-rate actuation is supported
   (``--actuation torque`` is refused).

The state machine is the Rust follower's for the nominal flight (``brain/transition.rs``):
``Waiting`` -> ``Ready`` (within ``trigger_e_max_m`` of its initial reference) -> ``Formation``
(the leader's status says its formation started while the leader is healthy); a leader that is
lost (no tracked pose for ``leader_lost_frames`` frames, or a stale, failed or landing status)
makes it ``Hold``; ``Rejoin`` (Section 2.6 with respect to the leader's current motion) once the
leader is healthy for ``rejoin_frames`` frames, ``Formation`` again within ``trigger_e_max_m``
of the reference; its own pose lost for ``own_lost_frames`` frames is ``Failed`` (level hover
thrust, the plant's failsafe acts). Simpler than the Rust brain: its hold is a hover at rest
where the hold began (the Rust brain brakes along a smooth profile), and it has no hand-over
(``--successor`` and ``--handover-offset`` are accepted and ignored, with a note).

Flags are ``follower-proc``'s, so that ``echelon run`` can start it with the same arguments
(``brain_command = ["python3", "examples/python_follower.py"]`` in a scenario's vehicle)::

    python3 examples/python_follower.py --swarm lab --scenario my.toml --vehicle p1 --clock lockstep
    python3 examples/python_follower.py --swarm lab --vehicle p1 --leader lead --offset 0.5,1,0

It ends cleanly on SIGTERM or SIGINT: it drops its ports and node and releases its claim. Exit
status 2: its flags or scenario are refused; 3: another process is the vehicle's brain.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib  # type: ignore[no-redef]

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "python"))  # the package from the repo, if not installed

import echelon  # noqa: E402
from echelon.messages import (  # noqa: E402
    CLOCK_SOURCE,
    BrainState,
    Command,
    CommandMode,
    Reference,
    Role,
    Status,
)

# The start error reported before the start is known (echelon_core::brain::UNKNOWN_START_ERROR_M).
UNKNOWN_START_ERROR_M = 1e9
U3 = np.array([0.0, 0.0, 1.0])


class Refused(Exception):
    """A flag or a scenario field that cannot be flown (exit status 2)."""


# ------------------------------------------------------------------------------------------
# Configuration: the scenario (TOML) with the Rust defaults, and the flags.
# ------------------------------------------------------------------------------------------

# The Rust defaults (shared/core/src/{quadrotor,tracking,generator,scenario,mocap,estimator}.rs).
DEFAULT_PARAMS = {"mass_kg": 0.1, "gravity_mps2": 9.81, "max_thrust_n": 4.0 * 0.1 * 9.81}
DEFAULT_TRACKING = {
    "k1": 0.5, "k2": 1.5, "k3": 10.0, "k4": 0.5, "kz": 1.0, "saturation_limit": 5.0,
    "min_vertical_thrust_mps2": 0.2 * 9.81, "max_body_rate_radps": 3.0,
}
DEFAULT_GENERATOR = {
    "k1": 0.3, "k2": 1.1, "k3": 0.17, "kz1": 0.2, "kz2": 1.0, "saturation_limit": 5.0,
    "substeps": 4,
}
DEFAULT_FORMATION = {
    "trigger_e_max_m": 0.1, "leader_lost_frames": 3, "status_stale_frames": 2,
    "rejoin_frames": 10, "own_lost_frames": 10,
}
DEFAULT_ESTIMATOR = {"kind": "kalman", "position_sigma_m": 0.001, "jerk_density_mps3_per_rthz": 0.2}
DEFAULT_OWN_STATE = {"disturbance_mps2_per_rthz": 1.0}


@dataclass
class Config:
    """Everything the brain needs, resolved from the scenario and the flags."""

    swarm: str
    vehicle: str
    leader: str
    offset: np.ndarray  # d = [dx dy dz], m
    mocap_rate_hz: float = 50.0
    params: dict = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    tracking: dict = field(default_factory=lambda: dict(DEFAULT_TRACKING))
    generator: dict = field(default_factory=lambda: dict(DEFAULT_GENERATOR))
    formation: dict = field(default_factory=lambda: dict(DEFAULT_FORMATION))
    estimator: dict = field(default_factory=lambda: dict(DEFAULT_ESTIMATOR))
    own_state: dict = field(default_factory=lambda: dict(DEFAULT_OWN_STATE))
    position_sigma_m: float = 0.0005  # the motion capture's (own-state filter)
    velocity_sigma_mps: float | None = None  # full-state model only


def parse_vec3(text: str) -> np.ndarray:
    """``dx,dy,dz`` as three finite numbers."""
    parts = text.split(",")
    try:
        v = [float(p) for p in parts]
    except ValueError:
        v = []
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"expected three finite numbers x,y,z, got {text!r}")
    return np.array(v)


def scenario_file(spec: str) -> Path:
    """A scenario file, or a built-in scenario's name (``scenarios/<name>.toml`` of the repo)."""
    p = Path(spec)
    if p.is_file():
        return p
    builtin = REPO / "scenarios" / f"{spec}.toml"
    if builtin.is_file():
        return builtin
    raise Refused(f"--scenario {spec!r}: no such file, and no built-in scenario of that name")


def merged(defaults: dict, given, where: str) -> dict:
    """``defaults`` with the fields of the TOML table ``given``; a non-table is refused."""
    out = dict(defaults)
    if given is None:
        return out
    if not isinstance(given, dict):
        raise Refused(f"{where}: expected a table, got {given!r}")
    out.update(given)
    return out


def finite_number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise Refused(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def config_from(args: argparse.Namespace) -> Config:
    """The scenario of ``--scenario`` (else the flags alone) with the flags written over it."""
    vehicle = args.vehicle
    leader, offset = args.leader, args.offset
    cfg_kw: dict = {}
    if args.scenario is not None:
        path = scenario_file(args.scenario)
        try:
            sc = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise Refused(f"{path}: {e}") from e
        vehicles = sc.get("vehicles", [])
        idx = next((i for i, v in enumerate(vehicles) if v.get("name") == vehicle), None)
        if idx is None:
            names = ", ".join(repr(v.get("name")) for v in vehicles)
            raise Refused(f"--vehicle {vehicle!r}: no such vehicle in {path} (it has {names})")
        v = vehicles[idx]
        at = f"{path}: vehicles[{idx}]"
        if leader is None:
            leader = v.get("leader")
            if leader is None:
                raise Refused(
                    f"vehicle {vehicle!r} is a leader in the scenario: run leader-proc for it"
                )
        if offset is None and v.get("offset_m") is not None:
            d = v["offset_m"]
            if not isinstance(d, list) or len(d) != 3:
                raise Refused(f"{at}.offset_m: expected [dx, dy, dz], got {d!r}")
            offset = np.array([finite_number(f"{at}.offset_m[{k}]", x) for k, x in enumerate(d)])
        defaults = sc.get("defaults", {})
        params = merged(DEFAULT_PARAMS, defaults.get("params"), f"{path}: defaults.params")
        if v.get("params") is not None:  # a vehicle's params replace the defaults' whole
            params = merged(DEFAULT_PARAMS, v["params"], f"{at}.params")
        cfg_kw["params"] = params
        cfg_kw["tracking"] = merged(
            DEFAULT_TRACKING, v.get("tracking", defaults.get("tracking")), f"{at}.tracking"
        )
        cfg_kw["generator"] = merged(
            DEFAULT_GENERATOR, v.get("generator", defaults.get("generator")), f"{at}.generator"
        )
        est = v.get("estimator", defaults.get("estimator"))
        cfg_kw["estimator"] = dict(est) if isinstance(est, dict) else dict(DEFAULT_ESTIMATOR)
        cfg_kw["own_state"] = merged(
            DEFAULT_OWN_STATE, defaults.get("own_state"), f"{path}: defaults.own_state"
        )
        cfg_kw["formation"] = merged(
            DEFAULT_FORMATION, sc.get("formation"), f"{path}: formation"
        )
        actuation = v.get("actuation", defaults.get("actuation", "body_rate"))
        if actuation != "body_rate":
            raise Refused(
                f"{at}.actuation = {actuation!r}: this brain commands body rates only (\"body_rate\")"
            )
        mocap = sc.get("mocap", {})
        cfg_kw["mocap_rate_hz"] = finite_number(
            f"{path}: mocap.rate_hz", mocap.get("rate_hz", 50.0)
        )
        model = mocap.get("model", {"kind": "pose"})
        if model.get("kind", "pose") == "full_state":
            cfg_kw["position_sigma_m"] = float(model.get("position_sigma_m", 0.2))
            cfg_kw["velocity_sigma_mps"] = float(model.get("velocity_sigma_mps", 0.1))
        else:
            cfg_kw["position_sigma_m"] = float(model.get("position_sigma_m", 0.0005))
    if leader is None:
        raise Refused("--leader NAME is required without --scenario")
    if offset is None:
        raise Refused("--offset dx,dy,dz is required without --scenario")
    if offset[0] == 0.0:
        raise Refused(
            "--offset: d_x = 0: Gamma of eq (15) is singular; choose a non-zero d_x"
        )
    cfg = Config(swarm=args.swarm, vehicle=vehicle, leader=leader, offset=offset, **cfg_kw)
    if args.estimator is not None:
        kind = args.estimator.strip().replace("-", "_")
        cfg.estimator = {"kind": kind}
    if args.trigger_e_max_m is not None:
        cfg.formation["trigger_e_max_m"] = args.trigger_e_max_m
    if args.mocap_rate_hz is not None:
        cfg.mocap_rate_hz = args.mocap_rate_hz
    if args.actuation is not None and args.actuation not in ("body-rate", "body_rate"):
        raise Refused(f"--actuation {args.actuation!r}: this brain commands body rates only")
    if not cfg.mocap_rate_hz > 0:
        raise Refused(f"mocap rate must be > 0 Hz, got {cfg.mocap_rate_hz}")
    for name in ("k1", "k2", "kz1", "kz2", "saturation_limit"):
        if not float(cfg.generator[name]) > 0:
            raise Refused(f"generator.{name} must be > 0, got {cfg.generator[name]}")
    return cfg


# ------------------------------------------------------------------------------------------
# The numerics: saturation, estimators, generator, tracking.
# ------------------------------------------------------------------------------------------


def sat(k: float, x):
    """σ_K(x) = K tanh(x/K), element-wise (Definition 1)."""
    return k * np.tanh(np.asarray(x) / k)


def sat_slope(k: float, x):
    """σ_K'(x) = 1 - tanh²(x/K)."""
    t = np.tanh(np.asarray(x) / k)
    return 1.0 - t * t


def rot2(psi: float) -> np.ndarray:
    """R(ψ) of (1)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


def skew2(x: float) -> np.ndarray:
    """S(x) = [0 -x; x 0]."""
    return np.array([[0.0, -x], [x, 0.0]])


def quat_to_matrix(wxyz) -> np.ndarray:
    """Body -> NED rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass
class Motion:
    """p_L, ṗ_L, p̈_L (NED, SI)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def extrapolated(self, dt: float) -> "Motion":
        return Motion(self.p + self.v * dt + self.a * (0.5 * dt * dt), self.v + self.a * dt, self.a)


class KalmanCA:
    """The constant-acceleration Kalman filter of ``estimator.rs`` (rows p, v, a; columns x, y, z)."""

    def __init__(self, sigma_m: float, jerk_density: float, nominal_dt: float):
        self.r = sigma_m * sigma_m
        self.q = jerk_density * jerk_density
        self.x = np.zeros((3, 3))
        self.cov = self._initial()
        self.last_t: float | None = None
        p = self._initial()
        for _ in range(200_000):  # steady-state posterior covariance (Riccati recursion)
            nxt = self._correct(self._predict(p, nominal_dt))[0]
            done = np.abs(nxt - p).max() <= 1e-12 * np.abs(nxt).max()
            p = nxt
            if done:
                break
        self.steady = p

    def _initial(self) -> np.ndarray:
        return np.diag([self.r, 9.0, 100.0])

    @staticmethod
    def _f(dt: float) -> np.ndarray:
        return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])

    def _predict(self, p: np.ndarray, dt: float) -> np.ndarray:
        f = self._f(dt)
        d2, d3 = dt * dt, dt * dt * dt
        d4, d5 = d3 * dt, d3 * d2
        q = np.array([[d5 / 20, d4 / 8, d3 / 6], [d4 / 8, d3 / 3, d2 / 2], [d3 / 6, d2 / 2, dt]])
        return f @ p @ f.T + q * self.q

    def _correct(self, p: np.ndarray):
        gain = p[:, 0] / (p[0, 0] + self.r)
        post = p - np.outer(gain, p[0, :])
        return (post + post.T) * 0.5, gain

    def ready(self) -> bool:
        return (
            self.last_t is not None
            and self.cov[1, 1] <= 1.5 * self.steady[1, 1]
            and self.cov[2, 2] <= 1.5 * self.steady[2, 2]
        )

    def reset(self) -> None:
        self.last_t = None
        self.x = np.zeros((3, 3))
        self.cov = self._initial()

    def update(self, t: float, pos: np.ndarray) -> Motion | None:
        if not (math.isfinite(t) and np.all(np.isfinite(pos))):
            return None
        if self.last_t is not None and not t > self.last_t:
            return None
        if self.last_t is None:
            self.x = np.zeros((3, 3))
            self.x[0, :] = pos
            self.cov = self._initial()
        else:
            dt = t - self.last_t
            prior = self._predict(self.cov, dt)
            predicted = self._f(dt) @ self.x
            innovation = pos - predicted[0, :]
            post, gain = self._correct(prior)
            self.x = predicted + np.outer(gain, innovation)
            self.cov = post
        self.last_t = t
        if not self.ready():
            return None
        return Motion(self.x[0].copy(), self.x[1].copy(), self.x[2].copy())


class OwnStateFilter:
    """The own-state filter of ``own_state.rs``: per axis [p, v], driven by the commanded
    acceleration, corrected by the measured position (and velocity when measured)."""

    def __init__(self, q_density: float, sigma_p: float, sigma_v: float | None):
        self.q = q_density * q_density
        self.sp = max(sigma_p, 1e-4)
        self.sv = None if sigma_v is None else max(sigma_v, 1e-3)
        self.x = np.zeros((3, 2))  # rows x, y, z; columns p, v
        self.cov = np.eye(2)
        self.last_t: float | None = None

    def update(self, t: float, accel: np.ndarray, pos: np.ndarray, vel: np.ndarray | None):
        finite = (
            math.isfinite(t) and np.all(np.isfinite(pos)) and np.all(np.isfinite(accel))
            and (vel is None or np.all(np.isfinite(vel)))
        )
        if self.last_t is None or not finite:
            if finite:
                v = np.zeros(3) if vel is None else vel
                self.x = np.column_stack([pos, v])
                sv = 1.0 if self.sv is None else self.sv
                self.cov = np.diag([self.sp**2, sv * sv])
                self.last_t = t
            return self.x[:, 0].copy(), self.x[:, 1].copy()
        dt = t - self.last_t
        if not (0.0 < dt < 1.0):
            self.last_t = None
            return self.update(t, accel, pos, vel)
        f = np.array([[1.0, dt], [0.0, 1.0]])
        qm = np.array([[dt**3 / 3, dt * dt / 2], [dt * dt / 2, dt]]) * self.q
        p_pred = f @ self.cov @ f.T + qm
        rp = self.sp**2
        if self.sv is not None and vel is not None:
            s = p_pred + np.diag([rp, self.sv**2])
            k = p_pred @ np.linalg.inv(s)
            new_cov = (np.eye(2) - k) @ p_pred
        else:
            s = p_pred[0, 0] + rp
            k = np.array([[p_pred[0, 0] / s, 0.0], [p_pred[1, 0] / s, 0.0]])
            h = np.array([[1.0, 0.0], [0.0, 0.0]])
            new_cov = (np.eye(2) - k @ h) @ p_pred
        for i in range(3):
            a = accel[i]
            xp = f @ self.x[i] + np.array([0.5 * dt * dt * a, dt * a])
            z = np.array([pos[i], xp[1] if vel is None else vel[i]])
            self.x[i] = xp + k @ (z - xp)
        self.cov = new_cov
        self.last_t = t
        return self.x[:, 0].copy(), self.x[:, 1].copy()


@dataclass
class Sample:
    """A reference for the tracking law: p_d and its first three derivatives (NED)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray

    @staticmethod
    def at_rest(p: np.ndarray) -> "Sample":
        z = np.zeros(3)
        return Sample(np.array(p, dtype=float), z, z.copy(), z.copy())


class Generator:
    """The trajectory generator of Section 2 (``generator.rs``): virtual vehicle state
    [x y z ψ u r v_z], integral state ξ, the law (20) and (34), RK4 with sub-steps."""

    def __init__(self, gains: dict, offset: np.ndarray):
        self.k1, self.k2, self.k3 = (float(gains[k]) for k in ("k1", "k2", "k3"))
        self.kz1, self.kz2 = float(gains["kz1"]), float(gains["kz2"])
        self.K = float(gains["saturation_limit"])
        self.substeps = int(gains.get("substeps", 4))
        self.d = np.array(offset, dtype=float)
        gamma = np.array([[1.0, -self.d[1]], [0.0, self.d[0]]])
        self.gamma_inv = np.linalg.inv(gamma)
        self.vv = np.zeros(7)  # x, y, z, psi, u, r, vz
        self.xi = np.zeros(2)
        self.last_input = np.zeros(3)  # T, tau, a_z

    def initialise(self, leader_p: np.ndarray, heading: float) -> None:
        """Section 2.6: p_F = p_L - R(ψ_L) d, heading ψ_L, at rest, ξ = 0."""
        xy = leader_p[:2] - rot2(heading) @ self.d[:2]
        self.vv = np.array([xy[0], xy[1], leader_p[2] - self.d[2], heading, 0.0, 0.0, 0.0])
        self.xi = np.zeros(2)
        self.last_input = np.zeros(3)

    def position(self) -> np.ndarray:
        return self.vv[:3].copy()

    @property
    def heading(self) -> float:
        return float(self.vv[3])

    def _errors(self, vv: np.ndarray, l: Motion):
        """e₁ (7), ė₁ (8), e₂ (12) for state ``vv``."""
        rt = rot2(vv[3]).T
        d = self.d[:2]
        u, r = vv[4], vv[5]
        e1 = rt @ (l.p[:2] - vv[:2]) - d
        rel_v = rt @ l.v[:2] - np.array([u, 0.0])
        e1_dot = -skew2(r) @ (e1 + d) + rel_v
        e2 = sat(self.K, e1) + (-skew2(r) @ d + rel_v) / self.k1
        return e1, e1_dot, e2, rt

    def control(self, vv: np.ndarray, xi: np.ndarray, l: Motion):
        """(20) and (34): the inputs [T τ a_z] and e₂."""
        e1, e1_dot, e2, rt = self._errors(vv, l)
        delta = -skew2(vv[5]) @ rt @ l.v[:2] + rt @ l.a[:2]
        sigma_dot = sat_slope(self.K, e1) * e1_dot
        mu = self.gamma_inv @ (
            delta + sigma_dot * self.k1 + e2 * (self.k1 * self.k2) + xi * (self.k1 * self.k3)
        )
        e_z = l.p[2] - vv[2] - self.d[2]
        e_z_dot = l.v[2] - vv[6]
        az = float(sat(self.K, l.a[2]) + sat(self.K, self.kz1 * e_z + self.kz2 * e_z_dot))
        return np.array([mu[0], mu[1], az]), e2

    @staticmethod
    def _rate(vv: np.ndarray, inp: np.ndarray) -> np.ndarray:
        psi, u, r, vz = vv[3], vv[4], vv[5], vv[6]
        return np.array([u * math.cos(psi), u * math.sin(psi), vz, r, inp[0], inp[1], inp[2]])

    def step(self, l: Motion, dt: float) -> bool:
        """Advances by ``dt`` on the leader's motion extrapolated over the step (RK4)."""
        if not (dt > 0 and math.isfinite(dt) and all(np.all(np.isfinite(x)) for x in (l.p, l.v, l.a))):
            return False
        h = dt / self.substeps
        vv, xi = self.vv.copy(), self.xi.copy()

        def ev(vv_, xi_, t):
            inp, e2 = self.control(vv_, xi_, l.extrapolated(t))
            return self._rate(vv_, inp), e2

        for i in range(self.substeps):
            t0 = i * h
            k1, x1 = ev(vv, xi, t0)
            k2, x2 = ev(vv + k1 * (h / 2), xi + x1 * (h / 2), t0 + h / 2)
            k3, x3 = ev(vv + k2 * (h / 2), xi + x2 * (h / 2), t0 + h / 2)
            k4, x4 = ev(vv + k3 * h, xi + x3 * h, t0 + h)
            vv = vv + (k1 + 2 * k2 + 2 * k3 + k4) * (h / 6)
            xi = xi + (x1 + 2 * x2 + 2 * x3 + x4) * (h / 6)
        if not (np.all(np.isfinite(vv)) and np.all(np.isfinite(xi))):
            return False
        self.vv, self.xi = vv, xi
        self.last_input, _ = self.control(vv, xi, l.extrapolated(dt))
        return True

    def errors(self, l: Motion):
        """e₁, e₂, e_z, ψ_r for the current state."""
        e1, _, e2, _ = self._errors(self.vv, l)
        e_z = float(l.p[2] - self.vv[2] - self.d[2])
        vl = l.v[:2]
        psi_r = 0.0
        if np.linalg.norm(vl) > 1e-6:
            psi_r = math.remainder(self.vv[3] - math.atan2(vl[1], vl[0]), math.tau)
        return e1, e2, e_z, psi_r

    def reference(self) -> Sample:
        """p_F, R[u 0]ᵀ, R[T ur]ᵀ, R[-ur² 2Tr+uτ]ᵀ (input rates taken as zero)."""
        x, y, z, psi, u, r, vz = self.vv
        rr = rot2(psi)
        t_in, tau, az = self.last_input
        v = rr @ np.array([u, 0.0])
        a = rr @ np.array([t_in, u * r])
        j = rr @ np.array([-u * r * r, 2 * t_in * r + u * tau])
        return Sample(
            np.array([x, y, z]), np.array([v[0], v[1], vz]), np.array([a[0], a[1], az]),
            np.array([j[0], j[1], 0.0]),
        )


def track(gains: dict, params: dict, p, v, rot, ref: Sample):
    """The body-rate variant of Section 3.2 / 4 (``tracking.rs``): e1 = p - p_d, e2 = v - ṗ_d
    (43), (44) (v in NED); s = k1 e1 + k2 e2, u* = -σ(s) (49); f = g u3 - p̈_d - u* with f_z
    bounded below, T_d = m ‖f‖ and r3d = f / ‖f‖ (47), (48); T = r3dᵀ r3 T_d (57); body rates
    Rᵀ S(r3d) ṙ3d + k3 S(u3) Rᵀ r3d, (66) without its (T_d/m) δ term, z rate 0, scaled down to
    max_body_rate_radps. Returns (thrust N, body rates rad/s, ‖p - p_d‖)."""
    k1, k2, k3 = float(gains["k1"]), float(gains["k2"]), float(gains["k3"])
    kk = float(gains["saturation_limit"])
    f_min = float(gains["min_vertical_thrust_mps2"])
    m, g = float(params["mass_kg"]), float(params["gravity_mps2"])
    rt = rot.T
    r3 = rot[:, 2]
    e1 = p - ref.p
    e2 = v - ref.v
    s = e1 * k1 + e2 * k2
    sig = sat(kk, s)
    sig1 = sat_slope(kk, s)
    f = U3 * g - ref.a + sig  # u* = -σ(s)
    bound = f[2] < f_min
    if bound:
        f[2] = f_min
    nf = max(float(np.linalg.norm(f)), 1e-9)
    td = m * nf
    r3d = f / nf
    thrust = td * float(r3d @ r3)
    acc = -r3 * (thrust / m) + U3 * g - ref.a  # ė₂
    sdot = e2 * k1 + acc * k2
    fdot = -ref.j + sig1 * sdot  # -p⃛_d - u̇*
    if bound:
        fdot[2] = 0.0
    r3d_dot = (fdot - r3d * float(r3d @ fdot)) / nf
    q = rt @ r3d
    ff = rt @ np.cross(r3d, r3d_dot) + np.cross(U3, q) * k3
    w = np.array([ff[0], ff[1], 0.0])
    n = float(np.linalg.norm(w))
    wmax = float(gains["max_body_rate_radps"])
    if n > wmax:
        w *= wmax / n
    return thrust, w, float(np.linalg.norm(e1))


# ------------------------------------------------------------------------------------------
# The brain: observation, state machine, outputs.
# ------------------------------------------------------------------------------------------


@dataclass
class Peer:
    """What a brain reads of another's status (echelon_core::brain::PeerStatus)."""

    frame: int
    state: int
    formation_started: bool
    start: np.ndarray | None
    start_heading: float
    heading: float

    @staticmethod
    def of(s) -> "Peer":
        try:
            state = int(BrainState(s.state))
        except ValueError:
            state = int(BrainState.Failed)
        return Peer(
            frame=int(s.frame),
            state=state,
            formation_started=s.formation_started != 0,
            start=np.array(list(s.start_position_ned_m)) if s.has_start != 0 else None,
            start_heading=float(s.start_heading_rad),
            heading=float(s.heading_rad),
        )


@dataclass
class Out:
    """One frame's outputs."""

    state: int
    command: tuple  # (mode, thrust N, body rates)
    ref: Sample
    start_error: float = UNKNOWN_START_ERROR_M
    tracking_error: float = 0.0
    formation_error: float = 0.0
    errors: tuple | None = None  # e1, e2, e_z, psi_r
    generator_active: bool = False


class FollowerBrain:
    """The follower's state machine and numerics for one frame at a time."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.f = cfg.formation
        est = cfg.estimator
        kind = est.get("kind", "kalman")
        if kind == "kalman":
            sigma = float(est.get("position_sigma_m", DEFAULT_ESTIMATOR["position_sigma_m"]))
            density = float(
                est.get("jerk_density_mps3_per_rthz", DEFAULT_ESTIMATOR["jerk_density_mps3_per_rthz"])
            )
        else:
            sigma, density = max(cfg.position_sigma_m, 1e-4), 0.2
            say(
                f"{cfg.vehicle}: estimator {kind!r} is not ported; using the Kalman filter with "
                f"sigma = {sigma} m, sqrt(q) = {density}"
            )
        self.estimator = KalmanCA(sigma, density, 1.0 / cfg.mocap_rate_hz)
        self.own = OwnStateFilter(
            float(cfg.own_state["disturbance_mps2_per_rthz"]), cfg.position_sigma_m,
            cfg.velocity_sigma_mps,
        )
        self.gen = Generator(cfg.generator, cfg.offset)
        self.state = int(BrainState.Waiting)
        self.start: tuple[np.ndarray, float] | None = None
        self.generator_on = False
        self.hold_at: np.ndarray | None = None
        self.leader_missing = 1 << 30
        self.leader_healthy = 0
        self.estimate: tuple[Motion, float] | None = None
        self.own_missing = 0
        self.own_seen = False
        self.last_thrust = 0.0
        self.last_command: tuple = (int(CommandMode.Disarm), 0.0, np.zeros(3))

    # -- observation -----------------------------------------------------------------------

    def own_state(self, pose, gyro):
        """Filtered own position and velocity, and attitude; None if not tracked."""
        if pose is None or pose.tracked == 0:
            self.own_missing += 1
            return None
        self.own_missing = 0
        self.own_seen = True
        rot = quat_to_matrix(pose.attitude_wxyz)
        r3 = rot[:, 2]
        p = np.array(list(pose.position_ned_m))
        m, g = float(self.cfg.params["mass_kg"]), float(self.cfg.params["gravity_mps2"])
        on_floor = p[2] > -0.02 and self.last_thrust * r3[2] <= m * g
        accel = np.zeros(3) if on_floor else -r3 * (self.last_thrust / m) + U3 * g
        vel = np.array(list(pose.velocity_ned_mps)) if pose.rates_valid != 0 else None
        pf, vf = self.own.update(float(pose.time_s), accel, p, vel)
        return pf, vf, rot

    def observe_leader(self, pose, status: Peer | None, frame: int) -> bool:
        """Feeds the leader's pose; whether the leader is healthy (observe.rs)."""
        if pose is not None and pose.tracked != 0:
            self.leader_missing = 0
            p = np.array(list(pose.position_ned_m))
            est = self.estimator.update(float(pose.time_s), p)
            if pose.rates_valid != 0:
                est = Motion(p, np.array(list(pose.velocity_ned_mps)),
                             np.array(list(pose.acceleration_ned_mps2)))
            if est is not None:
                self.estimate = (est, float(pose.time_s))
        else:
            self.leader_missing += 1
        fresh = status is not None and status.frame + int(self.f["status_stale_frames"]) >= frame \
            and status.state not in (int(BrainState.Failed), int(BrainState.Landing))
        ok = self.leader_missing < int(self.f["leader_lost_frames"]) and fresh
        if ok and (self.estimator.ready() or self.estimate is not None):
            self.leader_healthy += 1
        else:
            self.leader_healthy = 0
        if not ok and self.leader_missing == 2 * int(self.f["leader_lost_frames"]):
            self.estimator.reset()
        return ok

    def estimate_at(self, t: float) -> Motion | None:
        if self.estimate is None:
            return None
        m, t0 = self.estimate
        return m.extrapolated(t - t0) if t > t0 else m

    def rejoin_at(self, l: Motion, fallback_heading: float) -> float:
        vxy = l.v[:2]
        heading = math.atan2(vxy[1], vxy[0]) if np.linalg.norm(vxy) > 0.05 else fallback_heading
        self.gen.initialise(l.p, heading)
        self.gen.vv[4] = float(np.linalg.norm(vxy))
        self.gen.vv[6] = float(l.v[2])
        return heading

    # -- one frame -------------------------------------------------------------------------

    def step(self, frame: int, t: float, dt: float, pose, leader_pose, leader: Peer | None, gyro) -> Out:
        S = BrainState
        e_max = float(self.f["trigger_e_max_m"])
        own = self.own_state(pose, gyro)
        leader_ok = self.observe_leader(leader_pose, leader, frame)
        leader_started = leader is not None and leader.formation_started
        # Section 2.6: take a start as soon as the leader announces its own.
        if self.start is None and leader is not None and leader.start is not None:
            if not leader_started:
                self.gen.initialise(leader.start, leader.start_heading)
                self.start = (self.gen.position(), leader.start_heading)
            elif self.leader_healthy >= int(self.f["rejoin_frames"]) and self.estimate is not None:
                l = self.estimate_at(t)
                heading = self.rejoin_at(l, leader.heading)
                self.start = (self.gen.position(), heading)
                self.generator_on = True
                self.state = int(S.Rejoin)
        start_error = UNKNOWN_START_ERROR_M
        if self.start is not None and own is not None:
            start_error = float(np.linalg.norm(own[0] - self.start[0]))

        def follow():
            if self.leader_missing < int(self.f["leader_lost_frames"]):
                l = self.estimate_at(t)
                if l is not None:
                    self.gen.step(l, dt)

        st = self.state
        if st in (S.Waiting, S.Ready):
            if self.start is not None and leader_started and leader_ok:
                self.state = int(S.Formation)
                self.generator_on = True
                follow()
            elif self.start is not None and own is not None:
                self.state = int(S.Ready if start_error < e_max else S.Waiting)
        elif st in (S.Formation, S.Rejoin):
            if leader_ok:
                follow()
            else:
                self.state = int(S.Hold)
                self.hold_at = None if own is None else own[0].copy()
        elif st == S.Hold:
            if (
                self.leader_healthy >= int(self.f["rejoin_frames"])
                and leader_started and self.estimate is not None
            ):
                self.rejoin_at(self.estimate_at(t), leader.heading if leader else 0.0)
                self.generator_on = True
                self.hold_at = None
                self.state = int(S.Rejoin)
        # Its own pose: lost fails the brain, back it holds where it is.
        if self.own_missing >= int(self.f["own_lost_frames"]) and self.own_seen:
            self.state = int(S.Failed)
        elif self.state == S.Failed and own is not None:
            self.state = int(S.Hold)
            self.hold_at = own[0].copy()

        active = self.generator_on and self.state in (S.Formation, S.Rejoin, S.Leading)
        ref = None
        if self.state == S.Hold:
            ref = None if self.hold_at is None else Sample.at_rest(self.hold_at)
        elif self.start is not None and own is not None:
            ref = self.gen.reference() if active else Sample.at_rest(self.gen.position())
        out = Out(state=self.state, command=self.last_command, ref=ref or Sample.at_rest(np.zeros(3)),
                  start_error=start_error, generator_active=active)
        if own is not None and ref is not None and self.state != S.Failed:
            thrust, rates, err = track(self.cfg.tracking, self.cfg.params, own[0], own[1], own[2], ref)
            out.command = (int(CommandMode.ThrustBodyRates), thrust, rates)
            out.tracking_error = err
        elif self.state == S.Failed and self.last_command[0] != int(CommandMode.Disarm):
            m, g = float(self.cfg.params["mass_kg"]), float(self.cfg.params["gravity_mps2"])
            out.command = (int(CommandMode.ThrustBodyRates), m * g, np.zeros(3))
        if self.state == S.Rejoin and out.tracking_error < e_max:
            self.state = out.state = int(S.Formation)
        l = self.estimate_at(t)
        if l is not None:
            out.errors = self.gen.errors(l)
            e1, _, e_z, _ = out.errors
            out.formation_error = math.sqrt(float(e1 @ e1) + e_z * e_z)
        self.last_command = out.command
        mode, thrust, _ = out.command
        self.last_thrust = 0.0 if mode == int(CommandMode.Disarm) else min(
            max(thrust, 0.0), float(self.cfg.params["max_thrust_n"])
        )
        return out


# ------------------------------------------------------------------------------------------
# The bus: one frame in, one status, reference and command out.
# ------------------------------------------------------------------------------------------


def say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


class PoseSlot:
    """The newest due pose of a topic and the frame of the last one used (brain.rs)."""

    def __init__(self):
        self.newest = None
        self.used: int | None = None
        self.late = 0

    def take(self, k: int):
        p = self.newest
        if p is None or not (p.frame == k or self.used is None or p.frame > self.used):
            return None
        if p.frame != k:
            self.late += 1
        self.used = int(p.frame)
        return p


class PeerTracker:
    """The newest status of a peer for a frame before the current one."""

    def __init__(self, sub):
        self.sub = sub
        self.newest = None
        self.before = None

    def before_frame(self, k: int) -> Peer | None:
        for s in self.sub.drain():
            if self.newest is not None and self.newest.frame < s.frame:
                self.before = self.newest
            self.newest = s
        cands = [s for s in (self.newest, self.before) if s is not None and s.frame < k]
        return Peer.of(max(cands, key=lambda s: s.frame)) if cands else None


def set3(arr, values) -> None:
    for i, x in enumerate(values):
        arr[i] = float(x)


def run(cfg: Config, stop) -> None:
    name = cfg.vehicle
    with echelon.Swarm(cfg.swarm, node_name=f"{name}-brain") as swarm:
        claim = swarm.claim(f"brain.{name}")
        # Before any publisher exists: the plant accepts commands from this node alone.
        claim.record_node(swarm)
        tick_sub = swarm.subscribe(CLOCK_SOURCE, "frame", owner="mocap")
        own_sub = swarm.subscribe(name, "pose", owner="mocap")
        truth_sub = swarm.subscribe(name, "truth")
        leader_sub = swarm.subscribe(cfg.leader, "pose", owner="mocap")
        leader_status = PeerTracker(swarm.subscribe(cfg.leader, "status"))
        status_pub = swarm.publisher(name, "status")
        reference_pub = swarm.publisher(name, "reference")
        # Last: a lockstep plant starts the clock once this topic has a publisher.
        cmd_pub = swarm.publisher(name, "cmd")
        brain = FollowerBrain(cfg)
        own_slot, leader_slot = PoseSlot(), PoseSlot()
        last_frame: int | None = None
        last_time: float | None = None
        received = missed = late = from_future = 0
        say(
            f"{name}: python follower of {cfg.leader} at d = {cfg.offset.tolist()} in swarm "
            f"{cfg.swarm!r}"
        )
        while not stop["now"]:
            if not tick_sub.wait(0.2):
                continue
            ticks = tick_sub.drain()
            if not ticks:
                continue
            tick = ticks[-1]
            k = int(tick.frame)
            if last_frame is not None and k <= last_frame and k + 1 >= last_frame:
                continue  # nothing new
            if last_frame is not None and k > last_frame + 1:
                missed += k - last_frame - 1
                late += len(ticks) - 1
            t = float(tick.time_s)

            def pose_for(sub, slot):
                nonlocal from_future
                for p in sub.drain():
                    if p.frame <= k and p.time_s <= t + 1e-9:
                        slot.newest = p
                    else:
                        from_future += 1
                return slot.take(k)

            own = pose_for(own_sub, own_slot)
            if own is not None:
                received += 1
            lp = pose_for(leader_sub, leader_slot)
            peer = leader_status.before_frame(k)
            truth = truth_sub.latest()
            gyro = None if truth is None else np.array(list(truth.angular_velocity_body_radps))
            dt = t - last_time if last_time is not None and t > last_time else float(tick.dt_s)
            before = brain.state
            out = brain.step(k, t, dt, own, lp, peer, gyro)
            if out.state != before:
                say(f"{name}: {BrainState(before).name} -> {BrainState(out.state).name} at frame {k}")

            st = Status()
            st.frame, st.time_s = k, t
            st.start_error_m = out.start_error
            st.tracking_error_m = out.tracking_error
            st.formation_error_m = out.formation_error
            st.frames_received = received
            st.frames_rejected = own_sub.rejected + leader_sub.rejected + from_future
            st.frames_late = late + own_slot.late
            st.frames_missed = missed
            st.state = out.state
            st.role = int(Role.Follower)
            st.formation_started = 1 if brain.generator_on else 0
            if brain.start is not None:
                set3(st.start_position_ned_m, brain.start[0])
                st.start_heading_rad = brain.start[1]
                st.has_start = 1
            st.heading_rad = brain.gen.heading
            status_pub.publish(st)

            ref = Reference()
            ref.frame, ref.time_s = k, t
            set3(ref.ref_position_ned_m, out.ref.p)
            set3(ref.ref_velocity_ned_mps, out.ref.v)
            set3(ref.ref_acceleration_ned_mps2, out.ref.a)
            set3(ref.position_ned_m, brain.gen.position())
            ref.heading_rad = brain.gen.heading
            ref.speed_mps = float(brain.gen.vv[4])
            ref.yaw_rate_radps = float(brain.gen.vv[5])
            ref.vertical_velocity_mps = float(brain.gen.vv[6])
            if out.errors is not None:
                e1, e2, e_z, psi_r = out.errors
                ref.e1_m[0], ref.e1_m[1] = float(e1[0]), float(e1[1])
                ref.e2[0], ref.e2[1] = float(e2[0]), float(e2[1])
                ref.e_z_m, ref.psi_r_rad = e_z, psi_r
            ref.xi[0], ref.xi[1] = float(brain.gen.xi[0]), float(brain.gen.xi[1])
            ref.generator_on = 1 if out.generator_active else 0
            reference_pub.publish(ref)

            mode, thrust, rates = out.command
            cmd = Command()
            cmd.frame, cmd.time_s = k, t
            cmd.mode = mode
            if mode != int(CommandMode.Disarm):
                cmd.thrust_n = float(thrust)
                set3(cmd.body_rate_body_radps, rates)
            cmd_pub.publish(cmd)
            last_frame, last_time = k, t
        say(f"{name}: stopping (last frame {last_frame})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python_follower.py",
        description="A follower brain in Python: generator (20) of Section 2, tracking of Section 4",
    )
    ap.add_argument("--swarm", default="echelon")
    ap.add_argument("--vehicle", required=True)
    ap.add_argument("--scenario")
    ap.add_argument("--clock", help="accepted; the brain answers the clock's frames either way")
    ap.add_argument("--leader")
    ap.add_argument("--offset", type=parse_vec3, help="d = dx,dy,dz, m")
    ap.add_argument("--estimator")
    ap.add_argument("--actuation")
    ap.add_argument("--trigger-e-max-m", type=float)
    ap.add_argument("--mocap-rate-hz", type=float)
    ap.add_argument("--mocap-model", help="accepted and ignored (the scenario's model is read)")
    ap.add_argument("--successor", help="accepted and ignored: no hand-over in this brain")
    ap.add_argument("--handover-offset", help="accepted and ignored: no hand-over in this brain")
    # '--offset=-1,0,0' and '--offset -1,0,0' both work: negative numbers are values.
    argv = list(sys.argv[1:] if argv is None else argv)
    for i, a in enumerate(argv[:-1]):
        if a in ("--offset", "--handover-offset") and argv[i + 1].startswith("-"):
            argv[i] = f"{a}={argv[i + 1]}"
            argv[i + 1] = ""
    argv = [a for a in argv if a != ""]
    args = ap.parse_args(argv)
    try:
        cfg = config_from(args)
    except Refused as e:
        say(f"python_follower.py: error: {e}")
        return 2
    for flag in ("successor", "handover_offset"):
        if getattr(args, flag) is not None:
            say(f"{cfg.vehicle}: --{flag.replace('_', '-')} ignored: this brain holds and waits for its leader")
    stop = {"now": False}

    def on_signal(_sig, _frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        run(cfg, stop)
    except echelon.NameHeld as e:
        say(f"python_follower.py: error: {e}")
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
