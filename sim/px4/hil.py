"""What PX4's simulator link reads, computed from the world's ground truth, for all robots at once.

HIL_SENSOR (PX4 v1.12 simulator_mavlink units): accel m/s^2 and gyro rad/s in the FRD body,
magnetic field in gauss (FRD), absolute pressure hPa, pressure altitude m, temperature degC.
HIL_GPS: lat/lon 1e-7 deg, alt mm AMSL, eph/epv cm, NED velocity cm/s, course cdeg.

Noise (white, one seeded numpy stream drawn in a fixed order, so a seed repeats the draws):
accel 0.1 m/s^2 and gyro 0.005 rad/s (the PX4-style model's IMU noise, EstimatorNoise), mag
0.002 G (~0.4 % of the field), baro 0.1 m of altitude (pressure consistent with it), GNSS
position `gnss_noise_m` per axis (mission.sensors.gnss_noise_m) and velocity 0.05 m/s.
The Earth field is the model's constant MAG_NED_GAUSS (roughly Zurich, PX4's default home);
the atmosphere is ISA (sea level 1013.25 hPa, 15 degC, -6.5 K/km).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mission.schema import Home
from protocol.frames import flu_to_frd
from sim.mavlink.snapshot import MAG_NED_GAUSS
from sim.state import WorldState
from sim.world import quat_to_rot

EARTH_RADIUS_M = 6378137.0
FIELDS_IMU_MAG_BARO = 0x7 | 0x38 | 0x1C0 | 0x1A00      # accel, gyro, mag, abs pressure + alt + temperature


@dataclass(frozen=True)
class HilNoise:
    accel_m_s2: float = 0.1
    gyro_rad_s: float = 0.005
    mag_gauss: float = 0.002
    baro_alt_m: float = 0.1
    gps_pos_m: float = 0.02
    gps_vel_m_s: float = 0.05

    @classmethod
    def quiet(cls) -> "HilNoise":
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SensorSample:
    """One HIL_SENSOR per robot (row i = robot i + 1)."""
    accel_frd: np.ndarray      # (N, 3) m/s^2 specific force
    gyro_frd: np.ndarray       # (N, 3) rad/s
    mag_frd: np.ndarray        # (N, 3) gauss
    abs_pressure_hpa: np.ndarray
    pressure_alt_m: np.ndarray
    temperature_c: np.ndarray


@dataclass(frozen=True)
class GpsSample:
    """One HIL_GPS per robot, in the wire's integer units."""
    lat_e7: np.ndarray
    lon_e7: np.ndarray
    alt_mm: np.ndarray
    vel_ned_cm_s: np.ndarray   # (N, 3)
    ground_speed_cm_s: np.ndarray
    cog_cdeg: np.ndarray


def isa_pressure_hpa(alt_m):
    """ISA troposphere pressure (hPa) at altitude alt_m AMSL."""
    return 1013.25 * (1.0 - 2.25577e-5 * np.asarray(alt_m, float)) ** 5.25588


def isa_temperature_c(alt_m):
    return 15.0 - 6.5e-3 * np.asarray(alt_m, float)


class HilSensors:
    """Sensor and GNSS messages of N robots from WorldState (ENU world, FLU body)."""

    def __init__(self, home: Home, gravity_m_s2: float, rng: np.random.Generator, noise: HilNoise = HilNoise()):
        self.home, self.g, self.rng, self.noise = home, float(gravity_m_s2), rng, noise
        n, e, d = MAG_NED_GAUSS
        self._mag_enu = np.array([e, n, -d])

    def sensors(self, truth: WorldState) -> SensorSample:
        n, nz = len(truth.robot_pos_m), self.noise
        r = self.rng.standard_normal((n, 10))
        R = quat_to_rot(truth.robot_quat_xyzw)                       # body -> world
        f_world = truth.robot_accel_m_s2 + np.array([0.0, 0.0, self.g])
        acc = flu_to_frd(np.einsum("nji,nj->ni", R, f_world)) + nz.accel_m_s2 * r[:, 0:3]
        gyro = flu_to_frd(truth.robot_omega_rad_s) + nz.gyro_rad_s * r[:, 3:6]
        mag = flu_to_frd(np.einsum("nji,j->ni", R, self._mag_enu)) + nz.mag_gauss * r[:, 6:9]
        alt = self.home.alt_m + truth.robot_pos_m[:, 2] + nz.baro_alt_m * r[:, 9]
        return SensorSample(acc, gyro, mag, isa_pressure_hpa(alt), alt, isa_temperature_c(alt))

    def gps(self, truth: WorldState) -> GpsSample:
        n, nz = len(truth.robot_pos_m), self.noise
        r = self.rng.standard_normal((n, 6))
        pos = truth.robot_pos_m + nz.gps_pos_m * r[:, 0:3]
        vel = truth.robot_vel_m_s + nz.gps_vel_m_s * r[:, 3:6]
        lat0 = math.radians(self.home.lat_deg)
        lat = self.home.lat_deg + np.degrees(pos[:, 1] / EARTH_RADIUS_M)
        lon = self.home.lon_deg + np.degrees(pos[:, 0] / (EARTH_RADIUS_M * math.cos(lat0)))
        ned = np.stack([vel[:, 1], vel[:, 0], -vel[:, 2]], axis=1)
        speed = np.hypot(ned[:, 0], ned[:, 1])
        cog = np.where(speed > 0.2, np.degrees(np.arctan2(ned[:, 1], ned[:, 0])) % 360.0 * 100.0, 65535)
        return GpsSample(np.round(lat * 1e7).astype(np.int64), np.round(lon * 1e7).astype(np.int64),
                         np.round((self.home.alt_m + pos[:, 2]) * 1000.0).astype(np.int64),
                         np.round(ned * 100.0).astype(np.int64), np.round(speed * 100.0).astype(np.int64),
                         np.round(cog).astype(np.int64))


# PX4 quad_x geometry: motor k+1 at this angle from the nose (clockwise seen from above, i.e.
# towards the right wing) and spin (+1 CCW seen from above).
PX4_QUAD_X_ANGLES_DEG = (45.0, -135.0, -45.0, 135.0)
PX4_QUAD_X_SPIN = (1.0, 1.0, -1.0, -1.0)


def rotor_map(rotor_positions_flu: np.ndarray, spin_dirs: np.ndarray) -> np.ndarray:
    """(4,) index: the world's rotor j is driven by PX4 motor output `map[j]` (0-based), matched by
    arm direction; ValueError if an arm has no PX4 motor or the spin directions disagree."""
    out = np.empty(4, dtype=int)
    px4_dirs = np.array([[math.cos(math.radians(a)), -math.sin(math.radians(a))] for a in PX4_QUAD_X_ANGLES_DEG])
    for j, pos in enumerate(np.asarray(rotor_positions_flu, float)):
        u = pos[:2] / np.linalg.norm(pos[:2])
        k = int(np.argmax(px4_dirs @ u))
        if px4_dirs[k] @ u < 0.99:
            raise ValueError(f"rotor {j + 1} at {pos[:2]} is not on a PX4 quad_x arm")
        if PX4_QUAD_X_SPIN[k] != spin_dirs[j]:
            raise ValueError(f"rotor {j + 1} spins opposite to PX4 motor {k + 1}")
        out[j] = k
    if sorted(out) != [0, 1, 2, 3]:
        raise ValueError(f"rotors map onto PX4 motors {out + 1}: not one each")
    return out
