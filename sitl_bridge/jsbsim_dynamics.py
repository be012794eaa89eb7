"""One quadcopter as a JSBSim 6-DOF rigid body under a PX4-like cascade (``--dynamics jsbsim`` of the bridge).

The airframe is ours, ``sitl_bridge/aircraft/doorstep_quad`` (JSBSim XML): a 1.5 kg X quadcopter with four
brushless DC motors (JSBSim ``brushless_dc_motor``: voltage, back-EMF, coil resistance) turning fixed-pitch
10 in propellers (thrust and power coefficients against the advance ratio), rotor and body drag, and four
skid contacts on the ground. JSBSim integrates the rigid body, the motors' speeds, the ground reactions and
the atmosphere (steady wind, Dryden turbulence, a 1-cosine gust).

The flight controller is written here and runs at ``inner_hz`` (400 Hz), as PX4's does, in this order:

1. Altitude hold and setpoint limits, exactly as ``sim.dynamics._substep``: ``vz_sp = MPC_Z_P * (z_sp - z)``
   when ``z_hold``; horizontal speed <= MPC_XY_VEL_MAX, climb <= MPC_Z_VEL_MAX_UP, sink <= MPC_Z_VEL_MAX_DN.
2. Velocity PID (the gains of ``VelocityLoop``) to an acceleration setpoint, D on the measured acceleration
   (the velocity derivative, low-passed at ``MPC_VELD_LP`` as PX4 does), integrator bounded by
   ``int_limit_mps2``.
3. Thrust vector ``acc_sp - g``: vertical thrust within [MPC_THR_MIN, MPC_THR_MAX] of full thrust
   (``g / MPC_THR_HOVER``), tilt limited to MPC_TILTMAX_AIR with vertical priority.
4. Attitude setpoint from the thrust direction and the yaw setpoint (which integrates the yaw-rate setpoint);
   attitude P on the rotation-matrix error, plus the yaw-rate feed-forward, to body-rate setpoints.
5. Body-rate PID to an angular-acceleration setpoint, times the inertia (read from the model) -> torques.
6. Mixer (quad X, PX4's motor order) to four motor thrusts, roll/pitch before yaw, then each thrust to an
   ESC command by inverting the static motor + propeller model (PX4's thrust linearisation).

The ground: the vehicle may start on it (``pos_ned`` z >= -0.05 m). While landed the horizontal loop and
all integrators are held, the yaw setpoint follows the heading, and the motors idle at MPC_THR_MIN unless a
climb (vz_sp < -0.2 m/s) is asked for; the vehicle counts as flying once no foot touches the ground, and as
landed again once three feet carry it for 0.3 s with no climb asked for and |vz| < 0.3 m/s. JSBSim's
ground is at the home altitude above the (curved) ellipsoid, so it stays at z = 0 in local NED.

Frames and units: SI at the interface; local NED metres around the local origin (the mission's home, on
the ground), yaw 0 = north, clockwise positive. JSBSim's geodetic position is turned into local NED by a
flat-earth conversion around the home: north = dlat * (M + h0), east = dlon * (N + h0) * cos(lat0),
down = -(h - h0), with M and N the WGS-84 meridian and prime-vertical radii at the home latitude and h0 the
home altitude (errors of a few millimetres over the few hundred metres a mission spans).

Differences from the reduced model (``sim.dynamics``), by design: the attitude response comes out of the
rate and attitude loops and the motors' spin-up instead of a first-order lag; drag is linear rotor drag plus
a small quadratic body drag; the propellers lose thrust in a climb (CT(J)); wind acts through the airspeed
on the drag and the propellers; turbulence and gusts exist only here (the reduced model ignores them); there
is no white acceleration noise and no collision check (the bridge does that).
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.dynamics import GRAVITY_MPS2, Setpoint, VehicleState, VelocityLoop
from sitl_bridge.optional import require

jsbsim = require("jsbsim", extra="jsbsim", feature="--dynamics jsbsim")

AIRCRAFT_ROOT = Path(__file__).resolve().parent / "aircraft"
AIRCRAFT = "doorstep_quad"
HOME_LAT_DEG = 41.2757
HOME_LON_DEG = 1.9871

FT = 0.3048
LBF = 4.4482216152605
SLUG = 14.59390293720636
SLUG_FT2 = SLUG * FT * FT
RHO_SL = 1.225  # kg/m^3, the design density of the thrust linearisation (standard sea level)

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3

TURBULENCE_KINDS = ("none", "dryden")


@dataclass(frozen=True)
class AttitudeLoop:
    """Attitude and body-rate controller of the JSBSim vehicle (PX4's structure, gains in physical units).

    Rate gains act on the body-rate error and give an angular acceleration (rad/s^2), which the
    controller multiplies by the vehicle's inertia; they are tuned for the doorstep_quad airframe.
    """

    MC_ROLL_P: float = 12.0
    """Attitude P, roll, 1/s (rate setpoint per rad of error)."""
    MC_PITCH_P: float = 12.0
    MC_YAW_P: float = 2.8
    MC_ROLLRATE_MAX_DEG: float = 360.0
    """Roll-rate limit, deg/s (PX4's default is 220; raised for this light airframe so that a 45 deg tilt
    takes about 0.15 s, close to the reduced model's attitude lag)."""
    MC_PITCHRATE_MAX_DEG: float = 360.0
    MC_YAWRATE_MAX_DEG: float = 200.0
    rate_p: tuple[float, float, float] = (40.0, 40.0, 8.0)
    """Body-rate P, 1/s (angular acceleration per rad/s of error), roll, pitch, yaw."""
    rate_i: tuple[float, float, float] = (20.0, 20.0, 4.0)
    """Body-rate I, 1/s^2."""
    rate_d: tuple[float, float, float] = (0.5, 0.5, 0.0)
    """Body-rate D on the measured angular acceleration, dimensionless."""
    rate_int_limit: float = 10.0
    """Bound on each rate-integrator component, rad/s^2."""
    rate_d_lp_hz: float = 40.0
    """Low-pass cut-off of the angular-acceleration estimate for the D term."""
    MPC_VELD_LP: float = 5.0
    """Low-pass cut-off of the velocity derivative (D term of the velocity loop), Hz (PX4's default)."""
    inner_hz: float = 400.0
    """Rate of the controller and of JSBSim's integration (rounded to a whole number per step)."""


def _wgs84_radii(lat_rad: float) -> tuple[float, float]:
    s2 = math.sin(lat_rad) ** 2
    n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * s2)
    m = _WGS84_A * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * s2) ** 1.5
    return m, n


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _euler_to_dcm(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body -> NED rotation (ZYX Euler angles)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@dataclass(frozen=True)
class _Airframe:
    """What the flight controller knows of the airframe, read from the aircraft's XML files."""

    motor_xy: np.ndarray  # (4, 2) body x forward, y right, metres from the CG
    sense: np.ndarray  # (4,) JSBSim propeller sense (+1: an increase of thrust yaws the body clockwise)
    diameter_m: float
    ct0: float
    cp0: float
    kv_si: float  # rad/s per volt
    resistance_ohm: float
    no_load_a: float
    max_volts: float

    @classmethod
    def load(cls, aircraft_dir: Path) -> _Airframe:
        root = ET.parse(aircraft_dir / f"{AIRCRAFT}.xml").getroot()
        xy, sense, engine_file, prop_file = [], [], None, None
        for eng in root.find("propulsion").findall("engine"):
            thr = eng.find("thruster")
            loc = thr.find("location")
            scale = {"M": 1.0, "IN": 0.0254, "FT": FT}[loc.get("unit", "IN").upper()]
            x_struct = float(loc.find("x").text) * scale
            y_struct = float(loc.find("y").text) * scale
            xy.append((-x_struct, y_struct))  # structural x is aft
            sense.append(float(thr.find("sense").text))
            engine_file, prop_file = eng.get("file"), thr.get("file")
        motor = ET.parse(aircraft_dir / "Engines" / f"{engine_file}.xml").getroot()
        prop = ET.parse(aircraft_dir / "Engines" / f"{prop_file}.xml").getroot()
        d = prop.find("diameter")
        diameter = float(d.text) * {"IN": 0.0254, "M": 1.0, "FT": FT}[d.get("unit", "IN").upper()]
        tables = {t.get("name"): np.array(t.find("tableData").text.split(), dtype=float).reshape(-1, 2)
                  for t in prop.findall("table")}
        ct0 = float(np.interp(0.0, tables["C_THRUST"][:, 0], tables["C_THRUST"][:, 1]))
        cp0 = float(np.interp(0.0, tables["C_POWER"][:, 0], tables["C_POWER"][:, 1]))
        return cls(np.array(xy), np.array(sense), diameter, ct0, cp0,
                   float(motor.find("velocityconstant").text) * 2.0 * math.pi / 60.0,
                   float(motor.find("coilresistance").text), float(motor.find("noloadcurrent").text),
                   float(motor.find("maxvolts").text))

    def throttle_for_thrust(self, thrust_n: np.ndarray) -> np.ndarray:
        """ESC command for a static thrust (J = 0, design density): the motor + propeller model inverted."""
        t = np.maximum(thrust_n, 0.0)
        d = self.diameter_m
        n = np.sqrt(t / (self.ct0 * RHO_SL * d ** 4))  # rev/s
        omega = 2.0 * math.pi * n
        torque = self.cp0 * RHO_SL * n * n * d ** 5 / (2.0 * math.pi)
        current = torque * self.kv_si + np.where(t > 0.0, self.no_load_a, 0.0)
        volts = omega / self.kv_si + current * self.resistance_ohm
        return np.clip(volts / self.max_volts, 0.0, 1.0)

    @property
    def torque_per_thrust_m(self) -> float:
        """Steady reaction torque per newton of thrust, N m / N."""
        return self.cp0 * self.diameter_m / (2.0 * math.pi * self.ct0)


class JSBSimDynamics:
    """One quadcopter in JSBSim under a PX4-like cascade: velocity PID (PX4 gains from VelocityLoop) ->
    attitude (P) -> body rates (PID) -> mixer -> 4 motors.

    Args:
      pos_ned: start position, local NED metres (z = 0: on the ground; the vehicle then sits there with
        its motors idling until a climb is asked for; otherwise it starts hovering, motors spun up).
      yaw_rad: start heading (0 north, clockwise positive).
      loop: the velocity-loop parameters (PX4 names), shared with the reduced model.
      wind_ned: steady wind, m/s, the direction the air moves to.
      turbulence: ``"none"`` or ``"dryden"`` (JSBSim's MIL-F-8785C / MIL-HDBK-1797 Dryden model). JSBSim
        moves the vehicle through a frozen turbulence field at its airspeed, so it is felt in proportion to
        the airspeed (steady wind included): a hover in still air feels none.
      turbulence_windspeed_20ft_mps: the Dryden model's wind speed at 20 ft above the ground, which sets
        the turbulence intensity at low altitude (sigma_w = 0.1 x this, sigma_u = sigma_v larger by the
        altitude factor); e.g. 7.7 light, 15.4 moderate, 23 m/s severe (15 / 30 / 45 kt).
      gust_mps: peak of a 1-cosine gust (0: none), m/s, horizontal, towards ``gust_direction_deg``.
      gust_direction_deg: direction the gust air moves to, degrees, 0 north, clockwise.
      gust_start_s: when the gust begins, seconds of this vehicle's flight (0 = construction).
      gust_ramp_s: duration of the 1-cosine rise and of the fall, seconds.
      gust_duration_s: duration of the peak between rise and fall, seconds.
      physics_hz: rate of ``step`` (each advances exactly 1 / physics_hz s).
      seed: JSBSim's random seed (turbulence).
      home: (lat_deg, lon_deg, alt_m) of the local origin (ground level at the home).
      attitude_loop: the inner-loop gains.
    """

    def __init__(self, pos_ned, yaw_rad: float, *, loop: VelocityLoop | None = None, wind_ned=(0.0, 0.0, 0.0),
                 turbulence: str = "none", turbulence_windspeed_20ft_mps: float = 0.0, gust_mps: float = 0.0,
                 gust_direction_deg: float = 0.0, gust_start_s: float = 0.0, gust_ramp_s: float = 1.0,
                 gust_duration_s: float = 0.0, physics_hz: float = 50.0, seed: int = 0,
                 home: tuple[float, float, float] = (HOME_LAT_DEG, HOME_LON_DEG, 0.0),
                 attitude_loop: AttitudeLoop | None = None):
        if turbulence not in TURBULENCE_KINDS:
            raise ValueError(f"turbulence must be one of {TURBULENCE_KINDS} (got {turbulence!r})")
        if turbulence_windspeed_20ft_mps < 0.0 or gust_mps < 0.0 or gust_ramp_s <= 0.0 or gust_duration_s < 0.0:
            raise ValueError("turbulence and gust magnitudes and durations must be >= 0 (ramp > 0)")
        if not physics_hz > 0.0:
            raise ValueError(f"physics_hz must be > 0 (got {physics_hz})")
        self.loop = loop if loop is not None else VelocityLoop()
        self.att = attitude_loop if attitude_loop is not None else AttitudeLoop()
        self.physics_hz = float(physics_hz)
        self.n_inner = max(1, int(round(self.att.inner_hz / self.physics_hz)))
        self.dt = 1.0 / (self.physics_hz * self.n_inner)
        self.time_s = 0.0
        self._wind_steady = np.asarray(wind_ned, dtype=float).reshape(3)
        self._gust = (float(gust_mps), math.radians(gust_direction_deg), float(gust_start_s), float(gust_ramp_s),
                      float(gust_duration_s))
        self._gust_started = gust_mps <= 0.0

        pos = np.asarray(pos_ned, dtype=float).reshape(3)
        self._set_home(home)
        self.on_ground = pos[2] >= -0.05
        self.fdm = self._load_model()
        self._set_initial_conditions(pos, yaw_rad, seed)
        self._read_mass_properties()
        self._set_wind()
        self._set_turbulence(turbulence, turbulence_windspeed_20ft_mps)
        self._bind_properties()
        self._reset_controller(yaw_rad)
        self._settle()

        self.state = VehicleState.hovering(pos.reshape(1, 3), np.array([yaw_rad], dtype=float))
        self._read()
        self._vel_prev = self._vel.copy()
        self._pqr_prev = self._pqr.copy()
        self._publish()

    # ------------------------------------------------------------------------------------------------
    def _set_home(self, home: tuple[float, float, float]) -> None:
        """The local origin (lat_deg, lon_deg, alt_m) and the flat-earth radii around it."""
        self._lat0 = math.radians(home[0])
        self._lon0 = math.radians(home[1])
        self._h0 = float(home[2])
        m, n = _wgs84_radii(self._lat0)
        self._r_north = m + self._h0
        self._r_east = (n + self._h0) * math.cos(self._lat0)

    def _load_model(self):
        """The airframe (for the controller) and a JSBSim executive with it loaded, stepping at ``dt``."""
        aircraft_dir = AIRCRAFT_ROOT / AIRCRAFT
        self.airframe = _Airframe.load(aircraft_dir)
        jsbsim.FGJSBBase().debug_lvl = 0  # no start-up banner
        fdm = jsbsim.FGFDMExec(str(AIRCRAFT_ROOT))
        fdm.set_debug_level(0)
        fdm.set_aircraft_path(str(AIRCRAFT_ROOT))
        fdm.set_engine_path(str(aircraft_dir / "Engines"))
        fdm.set_systems_path(str(aircraft_dir))
        if not fdm.load_model(AIRCRAFT):
            raise RuntimeError(f"JSBSim could not load {aircraft_dir}")
        fdm.set_dt(self.dt)
        return fdm

    def _set_initial_conditions(self, pos: np.ndarray, yaw_rad: float, seed: int) -> None:
        """At ``pos`` (local NED; on the ground if ``on_ground``), level, heading ``yaw_rad``, at rest."""
        fdm = self.fdm
        h_agl = 0.0 if self.on_ground else -pos[2]
        fdm["ic/lat-geod-rad"] = self._lat0 + pos[0] / self._r_north
        fdm["ic/long-gc-rad"] = self._lon0 + pos[1] / self._r_east
        fdm["ic/terrain-elevation-ft"] = self._h0 / FT
        fdm["ic/h-agl-ft"] = h_agl / FT
        fdm["ic/psi-true-rad"] = yaw_rad % (2.0 * math.pi)
        fdm["ic/theta-rad"] = 0.0
        fdm["ic/phi-rad"] = 0.0
        self._zero_initial_rates()
        # JSBSim's generator takes seeds 0 and 1 for the same one: shift ours so that every seed differs
        fdm["simulation/randomseed"] = int(seed) + 1
        fdm["atmosphere/randomseed"] = int(seed) + 1
        if not fdm.run_ic():
            raise RuntimeError("JSBSim rejected the initial conditions")

    def _zero_initial_rates(self) -> None:
        for name in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            self.fdm[name] = 0.0

    def _read_mass_properties(self) -> None:
        """Mass and inertia from the model; full thrust per motor (hover at MPC_THR_HOVER) and the mixer."""
        fdm = self.fdm
        self.mass_kg = fdm["inertia/mass-slugs"] * SLUG
        with warnings.catch_warnings():  # the binding builds a numpy.matrix
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            self.inertia = np.array(fdm.get_mass_balance().get_J(), dtype=float) * SLUG_FT2  # kg m^2, body
        self._full_thrust_n = self.mass_kg * GRAVITY_MPS2 / self.loop.MPC_THR_HOVER / 4.0  # per motor
        # allocation: [collective, roll, pitch, yaw] = B @ motor thrusts
        xy, kq = self.airframe.motor_xy, self.airframe.torque_per_thrust_m
        b = np.vstack([np.ones(4), -xy[:, 1], xy[:, 0], self.airframe.sense * kq])
        self._mix = np.linalg.inv(b)

    def _set_wind(self) -> None:
        """The steady wind, NED."""
        fdm = self.fdm
        fdm["atmosphere/wind-north-fps"] = self._wind_steady[0] / FT
        fdm["atmosphere/wind-east-fps"] = self._wind_steady[1] / FT
        fdm["atmosphere/wind-down-fps"] = self._wind_steady[2] / FT

    def _set_turbulence(self, turbulence: str, windspeed_20ft_mps: float) -> None:
        fdm = self.fdm
        if turbulence == "dryden" and windspeed_20ft_mps > 0.0:
            fdm["atmosphere/turb-type"] = 3  # ttMilspec: Dryden spectrum, MIL-HDBK-1797 discretisation
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = windspeed_20ft_mps / FT
            # the probability-of-exceedance index: non-zero enables the model; its value only matters above
            # 1000 ft AGL, where the intensity comes from a table instead of the 20 ft wind speed
            fdm["atmosphere/turbulence/milspec/severity"] = 3
        else:
            fdm["atmosphere/turb-type"] = 0

    def _bind_properties(self) -> None:
        """The property nodes read and written every inner step."""
        pm = self.fdm.get_property_manager()
        node = pm.get_node
        self._n_lat, self._n_lon, self._n_h = node("position/lat-geod-rad"), node("position/long-gc-rad"), \
            node("position/h-sl-ft")
        self._n_vel = [node("velocities/v-north-fps"), node("velocities/v-east-fps"), node("velocities/v-down-fps")]
        self._n_att = [node("attitude/phi-rad"), node("attitude/theta-rad"), node("attitude/psi-rad")]
        self._n_pqr = [node("velocities/p-rad_sec"), node("velocities/q-rad_sec"), node("velocities/r-rad_sec")]
        self._n_thr = [node(f"fcs/throttle-cmd-norm[{i}]") for i in range(4)]
        self._n_wow = [node(f"gear/unit[{i}]/WOW") for i in range(4)]

    def _reset_controller(self, yaw_rad: float) -> None:
        self._vel_int = np.zeros(3)
        self._acc_f = np.zeros(3)
        self._rate_int = np.zeros(3)
        self._ang_acc_f = np.zeros(3)
        self._yaw_sp = float(yaw_rad)
        self._landed_timer = 0.0

    def _settle(self) -> None:
        """On the ground the feet take the weight with the motors idling; in the air the motors spin up to
        hover thrust while the airframe is held in place (JSBSim's hold-down), then it restarts at rest."""
        fdm = self.fdm
        idle = self.loop.MPC_THR_MIN * 4.0 * self._full_thrust_n if self.on_ground else self.mass_kg * GRAVITY_MPS2
        self._set_throttles(self.airframe.throttle_for_thrust(np.full(4, idle / 4.0)))
        fdm["forces/hold-down"] = 0 if self.on_ground else 1
        for _ in range(int(round(0.5 / self.dt))):
            fdm.run()
        fdm["forces/hold-down"] = 0
        if not self.on_ground:
            # the hold-down may have left a tiny drift: restart the body exactly at the start, motors spinning
            self._zero_initial_rates()
            fdm.run_ic()
            self._set_wind()

    def _set_throttles(self, thr: np.ndarray) -> None:
        for i in range(4):
            self._n_thr[i].set_double_value(float(thr[i]))

    # ------------------------------------------------------------------------------------------------
    @classmethod
    def from_mission(cls, mission, pos_ned, yaw_rad: float, loop: VelocityLoop | None = None, seed: int = 0,
                     **kwargs) -> JSBSimDynamics:
        """A vehicle under ``mission``'s home and wind (steady, turbulence, gust); ``kwargs`` go to the
        constructor (``physics_hz``, ``attitude_loop``)."""
        w, h = mission.wind, mission.home
        return cls(pos_ned, yaw_rad, loop=loop, wind_ned=(w.north_mps, w.east_mps, w.down_mps),
                   turbulence=w.turbulence, turbulence_windspeed_20ft_mps=w.turbulence_windspeed_20ft_mps,
                   gust_mps=w.gust_mps, gust_direction_deg=w.gust_direction_deg, gust_start_s=w.gust_start_s,
                   gust_ramp_s=w.gust_ramp_s, gust_duration_s=w.gust_duration_s, seed=seed,
                   home=(h.lat_deg, h.lon_deg, h.alt_m), **kwargs)

    # ------------------------------------------------------------------------------------------------
    def _read(self) -> None:
        lat = self._n_lat.get_double_value()
        lon = self._n_lon.get_double_value()
        h = self._n_h.get_double_value() * FT
        self._pos = np.array([(lat - self._lat0) * self._r_north,
                              _wrap(lon - self._lon0) * self._r_east,
                              -(h - self._h0)])
        self._vel = np.array([n.get_double_value() * FT for n in self._n_vel])
        self._euler = [n.get_double_value() for n in self._n_att]
        self._pqr = np.array([n.get_double_value() for n in self._n_pqr])

    def _publish(self) -> None:
        st = self.state
        st.pos_ned[0] = self._pos
        st.vel_ned[0] = self._vel
        st.acc_ned[0] = self._acc_f
        st.vel_int[0] = self._vel_int
        phi, theta, psi = self._euler
        st.yaw_rad[0] = _wrap(psi)
        _, q, r = self._pqr
        st.yaw_rate_rps[0] = (q * math.sin(phi) + r * math.cos(phi)) / max(math.cos(theta), 1e-6)

    def attitude(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw, radians (yaw in (-pi, pi], 0 north, clockwise)."""
        phi, theta, psi = self._euler
        return float(phi), float(theta), float(_wrap(psi))

    def body_rates(self) -> tuple[float, float, float]:
        """Body rates p, q, r, rad/s (FRD body axes)."""
        return float(self._pqr[0]), float(self._pqr[1]), float(self._pqr[2])

    def wind_ned(self) -> tuple[float, float, float]:
        """The air's velocity at the vehicle now (steady wind + gust + turbulence), NED, m/s."""
        f = self.fdm
        return (f["atmosphere/total-wind-north-fps"] * FT, f["atmosphere/total-wind-east-fps"] * FT,
                f["atmosphere/total-wind-down-fps"] * FT)

    def motor_throttles(self) -> tuple[float, float, float, float]:
        """The four ESC commands in [0, 1] (PX4 motor order)."""
        return tuple(float(n.get_double_value()) for n in self._n_thr)

    # ------------------------------------------------------------------------------------------------
    def step(self, setpoint: Setpoint) -> None:
        """Advance exactly 1 / physics_hz seconds under ``setpoint`` (batched, N = 1)."""
        vsp = np.asarray(setpoint.vel_ned, dtype=float).reshape(3)
        yawr_sp = float(np.asarray(setpoint.yaw_rate_rps).reshape(-1)[0])
        z_sp = float(np.asarray(setpoint.z_ned).reshape(-1)[0])
        z_hold = bool(np.asarray(setpoint.z_hold).reshape(-1)[0])
        for _ in range(self.n_inner):
            self._maybe_start_gust()
            self._control(vsp, yawr_sp, z_sp, z_hold)
            self.fdm.run()
            self.time_s += self.dt
            self._read()
            self._update_estimates()
        self._publish()

    def _maybe_start_gust(self) -> None:
        if self._gust_started:
            return
        mag, direction, start, ramp, steady = self._gust
        if self.time_s + 1e-9 >= start:
            fdm = self.fdm
            fdm["atmosphere/cosine-gust/startup-duration-sec"] = ramp
            fdm["atmosphere/cosine-gust/steady-duration-sec"] = steady
            fdm["atmosphere/cosine-gust/end-duration-sec"] = ramp
            fdm["atmosphere/cosine-gust/magnitude-ft_sec"] = mag / FT
            fdm["atmosphere/cosine-gust/frame"] = 3  # local NED
            fdm["atmosphere/cosine-gust/X-velocity-ft_sec"] = math.cos(direction)
            fdm["atmosphere/cosine-gust/Y-velocity-ft_sec"] = math.sin(direction)
            fdm["atmosphere/cosine-gust/Z-velocity-ft_sec"] = 0.0
            fdm["atmosphere/cosine-gust/start"] = 1
            self._gust_started = True

    def _update_estimates(self) -> None:
        dt = self.dt
        k = dt / (dt + 1.0 / (2.0 * math.pi * self.att.MPC_VELD_LP))
        self._acc_f += k * ((self._vel - self._vel_prev) / dt - self._acc_f)
        self._vel_prev = self._vel.copy()
        k = dt / (dt + 1.0 / (2.0 * math.pi * self.att.rate_d_lp_hz))
        self._ang_acc_f += k * ((self._pqr - self._pqr_prev) / dt - self._ang_acc_f)
        self._pqr_prev = self._pqr.copy()

    def _control(self, vsp: np.ndarray, yawr_sp: float, z_sp: float, z_hold: bool) -> None:
        sx, sy, sz = self._limited_setpoint(vsp, z_sp, z_hold)
        climb_asked = sz < -0.2
        self._detect_landing(climb_asked)
        if self.on_ground:
            self._vel_int[:] = 0.0
            self._rate_int[:] = 0.0
            self._yaw_sp = self._euler[2]
            sx = sy = 0.0
        ax, ay, az = self._velocity_pid(sx, sy, sz)
        thrust_vec, thrust_spec = self._thrust(ax, ay, az, climb_asked)
        rate_sp = self._attitude_control(thrust_vec, yawr_sp)
        torque = self._rate_control(rate_sp)
        self._set_throttles(self.airframe.throttle_for_thrust(self._mix_motors(thrust_spec, torque)))

    def _limited_setpoint(self, vsp: np.ndarray, z_sp: float, z_hold: bool) -> tuple[float, float, float]:
        """1. The velocity setpoint, NED m/s, as the reduced model: altitude hold, then the speed limits."""
        lp = self.loop
        sx, sy = vsp[0], vsp[1]
        sz = lp.MPC_Z_P * (z_sp - self._pos[2]) if z_hold else vsp[2]
        hs = math.hypot(sx, sy)
        if hs > lp.MPC_XY_VEL_MAX:
            sx *= lp.MPC_XY_VEL_MAX / hs
            sy *= lp.MPC_XY_VEL_MAX / hs
        sz = _clamp(sz, -lp.MPC_Z_VEL_MAX_UP, lp.MPC_Z_VEL_MAX_DN)
        return sx, sy, sz

    def _detect_landing(self, climb_asked: bool) -> None:
        """Flying once no foot touches the ground (and it rises); landed after 0.3 s on three feet, still."""
        wow = sum(n.get_double_value() > 0.5 for n in self._n_wow)
        vel = self._vel
        if self.on_ground:
            if wow == 0 and vel[2] < 0.0:
                self.on_ground = False
        else:
            if wow >= 3 and not climb_asked and abs(vel[2]) < 0.3:
                self._landed_timer += self.dt
                if self._landed_timer > 0.3:
                    self.on_ground = True
            else:
                self._landed_timer = 0.0

    def _velocity_pid(self, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
        """2. Velocity PID to an acceleration setpoint, NED m/s^2 (D on the measured acceleration); the
        integrator is held on the ground."""
        lp, dt, vel = self.loop, self.dt, self._vel
        ex, ey, ez = sx - vel[0], sy - vel[1], sz - vel[2]
        acc = self._acc_f
        vint = self._vel_int
        ax = lp.MPC_XY_VEL_P_ACC * ex + vint[0] - lp.MPC_XY_VEL_D_ACC * acc[0]
        ay = lp.MPC_XY_VEL_P_ACC * ey + vint[1] - lp.MPC_XY_VEL_D_ACC * acc[1]
        az = lp.MPC_Z_VEL_P_ACC * ez + vint[2] - lp.MPC_Z_VEL_D_ACC * acc[2]
        if not self.on_ground:
            lim = lp.int_limit_mps2
            vint[0] = _clamp(vint[0] + lp.MPC_XY_VEL_I_ACC * ex * dt, -lim, lim)
            vint[1] = _clamp(vint[1] + lp.MPC_XY_VEL_I_ACC * ey * dt, -lim, lim)
            vint[2] = _clamp(vint[2] + lp.MPC_Z_VEL_I_ACC * ez * dt, -lim, lim)
        return ax, ay, az

    def _thrust(self, ax: float, ay: float, az: float, climb_asked: bool) -> tuple[np.ndarray, float]:
        """3. Thrust vector (specific force, NED, m/s^2) with vertical priority and the tilt limit, and its
        magnitude within MPC_THR_MAX; idle on the ground unless a climb is asked for."""
        lp = self.loop
        g_full = GRAVITY_MPS2 / lp.MPC_THR_HOVER
        if self.on_ground and not climb_asked:
            tz = -lp.MPC_THR_MIN * g_full
            ax = ay = 0.0
        else:
            tz = _clamp(az - GRAVITY_MPS2, -lp.MPC_THR_MAX * g_full, -lp.MPC_THR_MIN * g_full)
        th_max = -tz * math.tan(math.radians(lp.MPC_TILTMAX_AIR_DEG))
        th = math.hypot(ax, ay)
        if th > th_max:
            ax *= th_max / th
            ay *= th_max / th
        thrust_vec = np.array([ax, ay, tz])
        thrust_spec = min(float(np.linalg.norm(thrust_vec)), lp.MPC_THR_MAX * g_full)  # m/s^2
        return thrust_vec, thrust_spec

    def _attitude_control(self, thrust_vec: np.ndarray, yawr_sp: float) -> np.ndarray:
        """4. Attitude setpoint (thrust direction, integrated yaw setpoint) and attitude P -> body-rate
        setpoint, rad/s, with the yaw-rate feed-forward and the rate limits."""
        att = self.att
        phi, theta, psi = self._euler
        self._yaw_sp = _wrap(self._yaw_sp + yawr_sp * self.dt)
        zd = -thrust_vec / np.linalg.norm(thrust_vec)
        yc = np.array([-math.sin(self._yaw_sp), math.cos(self._yaw_sp), 0.0])
        xd = np.cross(yc, zd)
        xd /= np.linalg.norm(xd)
        yd = np.cross(zd, xd)
        rd = np.column_stack((xd, yd, zd))
        r = _euler_to_dcm(phi, theta, psi)
        em = rd.T @ r - r.T @ rd
        e_r = 0.5 * np.array([em[2, 1], em[0, 2], em[1, 0]])
        rate_sp = -np.array([att.MC_ROLL_P, att.MC_PITCH_P, att.MC_YAW_P]) * e_r
        rate_sp += r[2, :] * yawr_sp  # yaw-rate feed-forward: the NED z axis in body axes
        lims = np.radians([att.MC_ROLLRATE_MAX_DEG, att.MC_PITCHRATE_MAX_DEG, att.MC_YAWRATE_MAX_DEG])
        return np.clip(rate_sp, -lims, lims)

    def _rate_control(self, rate_sp: np.ndarray) -> np.ndarray:
        """5. Body-rate PID -> angular acceleration, times the inertia (plus the gyroscopic term) -> torque, N m."""
        att = self.att
        e_w = rate_sp - self._pqr
        alpha = np.asarray(att.rate_p) * e_w + self._rate_int - np.asarray(att.rate_d) * self._ang_acc_f
        if not self.on_ground:
            # anti-windup as PX4's rate controller: the integrator gain fades out for large errors
            i_factor = np.maximum(0.0, 1.0 - (e_w / math.radians(400.0)) ** 2)
            self._rate_int = np.clip(self._rate_int + np.asarray(att.rate_i) * i_factor * e_w * self.dt,
                                     -att.rate_int_limit, att.rate_int_limit)
        jw = self.inertia @ self._pqr
        return self.inertia @ alpha + np.cross(self._pqr, jw)

    def _mix_motors(self, thrust_spec: float, torque: np.ndarray) -> np.ndarray:
        """6. Mixer: the four motor thrusts, N, roll/pitch first, then as much yaw as fits."""
        collective = thrust_spec * self.mass_kg
        t_max = self._full_thrust_n
        base = self._mix @ np.array([collective, torque[0], torque[1], 0.0])
        yaw = self._mix @ np.array([0.0, 0.0, 0.0, torque[2]])
        hi, lo = base.max(), base.min()
        if hi > t_max:
            base -= hi - t_max
        elif lo < 0.0:
            base += min(-lo, t_max - hi)
        k_yaw = 1.0
        for b, y in zip(base, yaw):
            if y > 0.0 and b + y > t_max:
                k_yaw = min(k_yaw, max(0.0, (t_max - b) / y))
            elif y < 0.0 and b + y < 0.0:
                k_yaw = min(k_yaw, max(0.0, -b / y))
        return np.clip(base + k_yaw * yaw, 0.0, t_max)
