"""The same manoeuvres flown by the PX4-style model (sim/autopilot) and by real PX4 SITL (sim/px4),
metrics side by side with the model/PX4 ratio.

    PYTHONPATH=. python tools/model_vs_px4.py [--px4 DIR] [--only model|px4] [--json OUT]

Each vehicle side (SimulatedSwarm.lockstep or Px4Swarm, the lockstep path of `swarmlift fly`) is
driven by one scripted MAVLink client: the project's pymavlink AutopilotLink on the robot's link
(commands and SET_POSITION_TARGET_LOCAL_NED, ENU converted at the link), never the flight stack's
law, so both autopilots get the same commands and setpoints at the same simulated times
(SCRIPT_*). Setpoints are relative to the position the link reports on the ground before arming
(PX4's local z is ~0 there, the model's the CoM height). Metrics are read from the world's truth.

Three flights per autopilot:
  free  one robot, cable not hooked: take-off to 5 m (NAV_TAKEOFF), offboard position hold, a 3 m
        east position step, an acceleration leg (+1.5 then -1.5 m/s^2 east, 2 s each, then a
        position setpoint at the ideal end point), then no more setpoints (offboard loss).
  load  one robot with a 2 kg payload on its 2.02 m cable: take-off to 1.6 m (cable slack), offboard
        over the payload, then a position step to 5 m that lifts the load, hover.
  force one robot, cable not hooked: take-off to 5 m, offboard position hold, then the world pushes
        the robot down with a scripted vertical force (World.set_external_force, -FORCE_N for
        FORCE_HOLD_S: a cable share loading) and takes it off again (the share unloading); the
        autopilots are not told. Figures per edge: peak altitude excursion, its time, time back
        within 0.1 m / 5 cm of the hold altitude, peak vertical speed; the hover-thrust estimate
        (model: its HTE; PX4: the ULog's hover_thrust_estimate, pyulog if installed) and the
        share of the force it has absorbed 2 s / 6 s after each edge.
Step metrics: rise 10-90 % of the commanded change, overshoot in % of it, settling = last time
outside a band of 2 % of the change (at least 5 cm) around the final value, steady error = final
value (mean of the last 2 s of the window) minus the commanded one. Failsafe: time from the last
setpoint to the first HEARTBEAT whose mode is no longer OFFBOARD (heartbeats requested at 50 Hz).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import common as M

from flightstack.link import open_link
from mission import MISSION_DIR
from mission.loader import parse_mission, read_yaml
from mission.schema import Mission
from sim.swarm import SimulatedSwarm, mavlink_sysid

CLIENT_SYSID = 245                  # the scripted client's MAVLink system id (a GCS-like source)
HEARTBEAT_HZ = 50.0                 # asked of the autopilot: mode changes seen within 20 ms
ARM_T_S = 9.0                       # both autopilots: arm at this simulated time (PX4 has a home by ~6 s)
TAKEOFF_M = 5.0
STEP_M = 3.0
ACC_M_S2 = 1.5
ACC_LEG_S = 2.0
LOAD_TAKEOFF_M = 1.6                # cable slack at this height 1.2 m beside the payload
LOAD_KG = 2.0
BAND_FRAC, BAND_MIN_M = 0.02, 0.05
FINAL_WINDOW_S = 2.0
TOLERANCE = 0.20                    # the issue's goal: each figure within 20 % of PX4's

# Free flight script (simulated seconds)
FREE_OFFBOARD_STREAM_T, FREE_OFFBOARD_T = 22.0, 23.0
FREE_STEP_T = 30.0
FREE_ACC_T = 40.0
FREE_HOLD_T = FREE_ACC_T + 2 * ACC_LEG_S
FREE_LOSS_T = 54.0
FREE_END_T = 62.0
# Load flight script
LOAD_OFFBOARD_STREAM_T, LOAD_OFFBOARD_T, LOAD_OVER_T = 18.0, 19.0, 20.0
LOAD_LIFT_T, LOAD_END_T = 30.0, 46.0
# Force flight script: hold from 22 s (as the free flight), push down at 30 s, release at 42 s
FORCE_N = 5.0
FORCE_ON_T, FORCE_HOLD_S = 30.0, 12.0
FORCE_OFF_T = FORCE_ON_T + FORCE_HOLD_S
FORCE_END_T = FORCE_OFF_T + 12.0


def free_mission() -> Mission:
    """hover_short with one robot whose cable is not hooked (the payload sits)."""
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d.update(name="model_vs_px4_free", duration_s=FREE_END_T)
    d["robots"] = {"list": [{"attached": False}], "ring_radius_m": 1.2}
    return parse_mission(d)


def force_mission() -> Mission:
    """The free flight's mission, long enough for the force steps."""
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d.update(name="model_vs_px4_force", duration_s=FORCE_END_T)
    d["robots"] = {"list": [{"attached": False}], "ring_radius_m": 1.2}
    return parse_mission(d)


def load_mission() -> Mission:
    """hover_short with one robot carrying a 2 kg payload on its 2.02 m cable."""
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d.update(name="model_vs_px4_load", duration_s=LOAD_END_T)
    d["payload"] = {**d["payload"], "mass_kg": LOAD_KG}
    d["robots"] = {"count": 1, "ring_radius_m": 1.2, "defaults": {"cable_length_m": 2.02}}
    return parse_mission(d)


# ---- metrics ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepMetrics:
    rise_s: float           # 10 % -> 90 % of the commanded change
    overshoot_pct: float    # beyond the commanded value, % of the change (0 if never beyond)
    settle_s: float         # from t0 to the last exit of the band around the final value
    ss_error_m: float       # final value - commanded value


def step_metrics(t: np.ndarray, y: np.ndarray, t0: float, y0: float, y1: float, t_end: float,
                 band_frac: float = BAND_FRAC, band_min: float = BAND_MIN_M,
                 final_window_s: float = FINAL_WINDOW_S) -> StepMetrics:
    """Step-response figures of y(t) for a commanded change y0 -> y1 at t0, over [t0, t_end)."""
    sel = (t >= t0) & (t < t_end)
    tt, yy = t[sel], y[sel]
    d = y1 - y0
    if tt.size < 3 or d == 0:
        raise ValueError(f"step_metrics: no samples or no change in [{t0}, {t_end})")
    p = (yy - y0) / d                              # progress 0 -> 1
    rise = _first(tt, p >= 0.9) - _first(tt, p >= 0.1)
    overshoot = max(0.0, float(np.max(p)) - 1.0) * 100.0
    final = float(np.mean(yy[tt >= t_end - final_window_s]))
    band = max(band_frac * abs(d), band_min)
    out = np.abs(yy - final) > band
    if not out.any():
        settle = 0.0
    elif out[-1]:
        settle = math.nan                          # never settled inside the window
    else:
        settle = float(tt[np.nonzero(out)[0][-1] + 1] - t0)
    return StepMetrics(float(rise), overshoot, settle, final - y1)


def _first(t: np.ndarray, cond: np.ndarray) -> float:
    k = np.nonzero(cond)[0]
    return float(t[k[0]]) if k.size else math.nan


# ---- the scripted client ------------------------------------------------------------------------

@dataclass
class Trace:
    t: list
    pos: list
    vel: list
    payload: list
    mode: list
    acc: list


class ScriptedClient:
    """Arm, take off, offboard setpoints at fixed simulated times, through one AutopilotLink."""

    def __init__(self, swarm, mission: Mission, params: dict[str, float] | None = None):
        self.tr = swarm.companion_transport(0)
        self.link = open_link("memory://", mavlink_sysid(1), transport=self.tr)
        self.mav = M.MAVLink(None, srcSystem=CLIENT_SYSID, srcComponent=M.MAV_COMP_ID_MISSIONPLANNER)
        self.ground_link = None              # link position before arming (ENU, the setpoint frame)
        self.arm_cmd = self.tko_cmd = self.off_cmd = None
        self.t_takeoff = math.nan
        self.t_last_sp = math.nan
        self._hb_asked = -1.0
        self.params = dict(params or {})    # PARAM_SET at start (the model-tuning experiments)
        self.world = None                    # the shared PyBullet world (scripted disturbances)
        self.force_z_n = 0.0

    def set_params(self) -> None:
        for name, value in self.params.items():
            self.tr.write(M.MAVLink_param_set_message(mavlink_sysid(1), 1, name.encode(), float(value),
                                                      M.MAV_PARAM_TYPE_REAL32).pack(self.mav))

    def ask_heartbeats(self, t: float) -> None:
        if t - self._hb_asked >= 2.0:        # repeated: the model's link is up at once, PX4's after boot
            self._hb_asked = t
            self.tr.write(M.MAVLink_command_long_message(mavlink_sysid(1), 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                         M.MAVLINK_MSG_ID_HEARTBEAT, 1e6 / HEARTBEAT_HZ,
                                                         0, 0, 0, 0, 0).pack(self.mav))

    def arm_and_takeoff(self, t: float, alt_m: float) -> None:
        tel = self.link.telemetry
        if self.arm_cmd is None:
            if t >= ARM_T_S - 1.0 and np.all(np.isfinite(tel.position_m)):
                self.ground_link = tel.position_m.copy()
            if t >= ARM_T_S and tel.armable and tel.home_geodetic is not None and self.ground_link is not None:
                self.arm_cmd = self.link.command_arm(t, True)
        elif self.arm_cmd.ok and self.tko_cmd is None:
            self.tko_cmd = self.link.command_takeoff(t, alt_m)
            self.t_takeoff = t

    def setpoint(self, t: float, rel_pos=None, acc=None) -> None:
        g = self.ground_link
        self.link.send_setpoint(t, position_m=None if rel_pos is None else g + np.asarray(rel_pos, float),
                                acceleration_m_s2=acc)
        self.t_last_sp = t


def _free_script(c: ScriptedClient, t: float, start_xy, payload_xy) -> None:
    c.arm_and_takeoff(t, TAKEOFF_M)
    if t < FREE_OFFBOARD_STREAM_T or c.ground_link is None:
        return
    if t < FREE_STEP_T:
        c.setpoint(t, (0, 0, TAKEOFF_M))
    elif t < FREE_ACC_T:
        c.setpoint(t, (STEP_M, 0, TAKEOFF_M))
    elif t < FREE_ACC_T + ACC_LEG_S:
        c.setpoint(t, acc=(ACC_M_S2, 0.0, 0.0))
    elif t < FREE_HOLD_T:
        c.setpoint(t, acc=(-ACC_M_S2, 0.0, 0.0))
    elif t < FREE_LOSS_T:
        c.setpoint(t, (STEP_M + ACC_M_S2 * ACC_LEG_S ** 2, 0, TAKEOFF_M))
    if t >= FREE_OFFBOARD_T and c.off_cmd is None:
        c.off_cmd = c.link.command_offboard(t)


def _load_script(c: ScriptedClient, t: float, start_xy, payload_xy) -> None:
    c.arm_and_takeoff(t, LOAD_TAKEOFF_M)
    if t < LOAD_OFFBOARD_STREAM_T or c.ground_link is None:
        return
    over = (payload_xy[0] - start_xy[0], payload_xy[1] - start_xy[1])
    if t < LOAD_OVER_T:
        c.setpoint(t, (0, 0, LOAD_TAKEOFF_M))
    elif t < LOAD_LIFT_T:
        c.setpoint(t, (over[0], over[1], LOAD_TAKEOFF_M))
    else:
        c.setpoint(t, (over[0], over[1], TAKEOFF_M))
    if t >= LOAD_OFFBOARD_T and c.off_cmd is None:
        c.off_cmd = c.link.command_offboard(t)


def _force_script(c: ScriptedClient, t: float, start_xy, payload_xy) -> None:
    c.arm_and_takeoff(t, TAKEOFF_M)
    if t < FREE_OFFBOARD_STREAM_T or c.ground_link is None:
        return
    c.setpoint(t, (0, 0, TAKEOFF_M))
    if t >= FREE_OFFBOARD_T and c.off_cmd is None:
        c.off_cmd = c.link.command_offboard(t)
    fz = -FORCE_N if FORCE_ON_T <= t < FORCE_OFF_T else 0.0
    if fz != c.force_z_n:
        c.world.set_external_force(0, (0.0, 0.0, fz))
        c.force_z_n = fz


def fly_script(mission: Mission, autopilot: str, script, end_t: float, px4=None,
               params: dict[str, float] | None = None, ulog_dir: Path | None = None) -> tuple[dict, ScriptedClient]:
    """Fly `script(client, t, start_xy, payload_xy)` on one vehicle side; returns the trace arrays
    (the model's also its hover-thrust estimate `hte` and vertical velocity integrator `vel_int_z`;
    PX4's ULogs are copied into ulog_dir when given, and `px4_offset_s` is PX4's clock minus the
    world's)."""
    if autopilot == "px4":
        from sim.px4.swarm import Px4Swarm
        swarm = Px4Swarm(mission, mission.seed, px4=px4, ulog_dir=ulog_dir)
    else:
        swarm = SimulatedSwarm.lockstep(mission, mission.seed)
    tr = Trace([], [], [], [], [], [])
    bank = swarm.world.autopilot
    hte, vint, px4_offset_s = [], [], math.nan
    try:
        c = ScriptedClient(swarm, mission, params)
        c.world = swarm.world
        c.max_thrust_n = float(swarm.world.airframe.max_thrust_n * swarm.world.thrust_scale[0])
        truth = swarm.truth()
        start_xy, payload_xy = truth.robot_pos_m[0, :2].copy(), truth.payload_pos_m[:2].copy()
        while True:
            tk = swarm.begin_tick()
            t = tk.t_s
            c.link.poll(t)
            c.ask_heartbeats(t)
            script(c, t, start_xy, payload_xy)
            tr.t.append(t)
            tr.pos.append(tk.truth.robot_pos_m[0].copy())
            tr.vel.append(tk.truth.robot_vel_m_s[0].copy())
            tr.payload.append(tk.truth.payload_pos_m.copy())
            tr.mode.append(c.link.telemetry.mode)
            tr.acc.append(tk.truth.robot_accel_m_s2[0].copy())
            if bank is not None:
                hte.append(float(bank.hover_thrust[0]))
                vint.append(float(bank.pos_ctl.vel_int[0, 2]))
            if tk.t_s == 0.0:
                c.set_params()
            if t >= end_t:
                break
            swarm.end_tick()
        c.link.close()
        if autopilot == "px4":
            px4_offset_s = swarm.px4.bridge.offset_us * 1e-6
    finally:
        swarm.close()
    arr = {k: np.asarray(v) for k, v in asdict(tr).items() if k != "mode"}
    arr["mode"] = list(tr.mode)
    if bank is not None:
        arr["hte"], arr["vel_int_z"] = np.asarray(hte), np.asarray(vint)
    arr["px4_offset_s"] = px4_offset_s
    return arr, c


def free_metrics(d: dict, c: ScriptedClient) -> dict:
    t, p, v = d["t"], d["pos"], d["vel"]
    z0 = float(p[0, 2])
    out = {}
    tko = step_metrics(t, p[:, 2] - z0, c.t_takeoff, 0.0, TAKEOFF_M, FREE_OFFBOARD_STREAM_T)
    out.update({f"takeoff {k}": val for k, val in asdict(tko).items()})
    x0 = float(np.interp(FREE_STEP_T, t, p[:, 0]))
    st = step_metrics(t, p[:, 0], FREE_STEP_T, x0, x0 + STEP_M, FREE_ACC_T)
    out.update({f"pos step {k}": val for k, val in asdict(st).items()})
    # acceleration leg: the east acceleration (truth velocity, central differences) against the command
    ax = np.gradient(v[:, 0], t)
    acc = step_metrics(t, ax, FREE_ACC_T, 0.0, ACC_M_S2, FREE_ACC_T + ACC_LEG_S, band_min=0.1 * ACC_M_S2,
                       final_window_s=0.5)
    out["acc leg rise_s"] = acc.rise_s
    out["acc leg overshoot_pct"] = acc.overshoot_pct
    out["acc leg v_east at 2 s (ideal 3.0) m/s"] = float(np.interp(FREE_ACC_T + ACC_LEG_S, t, v[:, 0]))
    xs = np.interp([FREE_ACC_T, FREE_HOLD_T], t, p[:, 0])
    out["acc leg east displacement at 4 s (ideal 6.0) m"] = float(xs[1] - xs[0])
    out["acc leg v_east at 4 s (ideal 0) m/s"] = float(np.interp(FREE_HOLD_T, t, v[:, 0]))
    sel = (t >= FREE_ACC_T) & (t < FREE_HOLD_T)
    out["acc leg altitude change max m"] = float(np.max(np.abs(p[sel, 2] - np.interp(FREE_ACC_T, t, p[:, 2]))))
    # offboard loss
    modes = d["mode"]
    k = next((i for i, (tt, m) in enumerate(zip(t, modes)) if tt > c.t_last_sp and m != "OFFBOARD"), None)
    out["offboard loss delay s"] = float(t[k] - c.t_last_sp) if k is not None else math.nan
    out["offboard loss mode"] = modes[k] if k is not None else "none"
    sel = t >= FREE_END_T - 4.0
    out["after loss drift max m"] = float(np.max(np.linalg.norm(p[sel] - p[sel][0], axis=1)))
    return out


def load_metrics(d: dict, c: ScriptedClient) -> dict:
    t, p = d["t"], d["pos"]
    z0 = float(p[0, 2])
    zs = float(np.interp(LOAD_LIFT_T, t, p[:, 2]))
    st = step_metrics(t, p[:, 2] - z0, LOAD_LIFT_T, zs - z0, TAKEOFF_M, LOAD_END_T)
    out = {f"2 kg lift {k}": val for k, val in asdict(st).items()}
    sel = t >= LOAD_END_T - 4.0
    out["2 kg hover z std m"] = float(np.std(p[sel, 2]))
    out["2 kg payload height m"] = float(np.mean(d["payload"][sel, 2]))
    return out


def ulog_series(ulog_dir: Path, offset_s: float) -> dict:
    """PX4's hover-thrust estimate, EKF2's z accelerometer bias and the parameters in use, from
    the newest ULog in ulog_dir (world time = ULog time - offset_s). Empty without pyulog."""
    try:
        from pyulog import ULog
    except ImportError:
        return {}
    logs = sorted(Path(ulog_dir).glob("*.ulg"), key=lambda f: f.stat().st_mtime)
    if not logs:
        return {}
    u = ULog(str(logs[-1]), ["hover_thrust_estimate", "estimator_sensor_bias", "vehicle_local_position_setpoint"])
    out = {"params": {k: float(v) for k, v in u.initial_parameters.items()
                      if k.startswith(("MPC_Z_", "MPC_THR_", "MPC_USE_HTE", "HTE_", "THR_MDL_FAC", "EKF2_ABL",
                                       "EKF2_ACC_B", "EKF2_ACC_N", "BAT_V_"))}}
    for m in u.data_list:
        t = m.data["timestamp"] * 1e-6 - offset_s
        if m.name == "hover_thrust_estimate" and m.multi_id == 0:
            ok = np.isfinite(m.data["hover_thrust"])
            out["hte_t"], out["hte"] = t[ok], m.data["hover_thrust"][ok]
            out["hte_valid"] = m.data["valid"][ok]
        elif m.name == "estimator_sensor_bias" and m.multi_id == 0:
            out["acc_bias_t"], out["acc_bias_z"] = t, m.data["accel_bias[2]"]
        elif m.name == "vehicle_local_position_setpoint" and m.multi_id == 0:
            out["sp_t"], out["thrust_z"] = t, -m.data["thrust[2]"]
    return out


def _edge_metrics(t, z, vz, z_ref, t0, t1, hte_t, hte, dh_full, tag) -> dict:
    """Figures of one force edge at t0 (window [t0, t1)): see the module docstring."""
    sel = (t >= t0) & (t < t1)
    tt, dz = t[sel], z[sel] - z_ref
    k = int(np.argmax(np.abs(dz)))
    out = {f"{tag} peak dz m": float(dz[k]), f"{tag} peak time s": float(tt[k] - t0)}
    for band, name in ((0.1, "0.1 m"), (0.05, "5 cm")):
        outside = np.abs(dz) > band
        if not outside.any():
            back = 0.0
        elif outside[-1]:
            back = math.nan
        else:
            back = float(tt[np.nonzero(outside)[0][-1] + 1] - t0)
        out[f"{tag} back within {name} s"] = back
    out[f"{tag} peak vertical speed m/s"] = float(np.max(np.abs(vz[sel])))
    out[f"{tag} dz at 4 s m"] = float(np.interp(t0 + 4.0, t, z) - z_ref)
    if hte_t is not None and len(hte_t) > 2:
        h0 = float(np.interp(t0, hte_t, hte))
        for after in (2.0, 6.0):
            out[f"{tag} HTE share at {after:.0f} s"] = float((np.interp(t0 + after, hte_t, hte) - h0) / dh_full)
    return out


def force_metrics(d: dict, c: ScriptedClient, hte_t=None, hte=None) -> dict:
    """The two edges of the force step; hte_t/hte: the hover-thrust estimate (the model's own
    trace when not given)."""
    t, p, v = d["t"], d["pos"], d["vel"]
    if hte_t is None and "hte" in d:
        hte_t, hte = t, d["hte"]
    sel = (t >= FORCE_ON_T - 2.0) & (t < FORCE_ON_T)
    z_ref = float(np.mean(p[sel, 2]))
    dh = FORCE_N / float(d["max_thrust_n"])        # hover-thrust change that carries the force
    out = {}
    out.update(_edge_metrics(t, p[:, 2], v[:, 2], z_ref, FORCE_ON_T, FORCE_OFF_T, hte_t, hte, dh, "force on"))
    out.update(_edge_metrics(t, p[:, 2], v[:, 2], z_ref, FORCE_OFF_T, FORCE_END_T, hte_t, hte, -dh, "force off"))
    return out


def run(autopilot: str, px4=None, traces: Path | None = None, params: dict[str, float] | None = None,
        which: list[str] | None = None) -> dict:
    res = {}
    flights = {"free": (free_mission(), _free_script, FREE_END_T, free_metrics),
               "load": (load_mission(), _load_script, LOAD_END_T, load_metrics),
               "force": (force_mission(), _force_script, FORCE_END_T, force_metrics)}
    for name in (which or flights):
        mission, script, end, metrics = flights[name]
        w0 = time.perf_counter()
        ulog_dir = None
        if autopilot == "px4" and traces is not None:
            ulog_dir = traces / f"ulog-{mission.name}"
        d, c = fly_script(mission, autopilot, script, end, px4=px4, params=params, ulog_dir=ulog_dir)
        d["max_thrust_n"] = c.max_thrust_n
        if name == "force" and ulog_dir is not None:
            u = ulog_series(ulog_dir, d["px4_offset_s"])
            for k, val in u.items():
                if k != "params":
                    d[k] = val
            if "params" in u:
                (traces / f"px4-params-{mission.name}.json").write_text(json.dumps(u["params"], indent=1) + "\n")
            res.update(metrics(d, c, u.get("hte_t"), u.get("hte")))
        else:
            res.update(metrics(d, c))
        if traces is not None:
            traces.mkdir(parents=True, exist_ok=True)
            np.savez(traces / f"{autopilot}-{mission.name}.npz", **{k: np.asarray(v) for k, v in d.items()})
        res[f"wall s ({mission.name})"] = time.perf_counter() - w0
    return res


def _fmt(v) -> str:
    return v if isinstance(v, str) else f"{v:.3f}"


def table(model: dict, px4: dict | None) -> str:
    rows = ["| metric | model | PX4 | model/PX4 | within 20 % |", "|---|---|---|---|---|"]
    for k, mv in model.items():
        if k.startswith("wall"):
            continue
        pv = None if px4 is None else px4.get(k)
        ratio, ok = "", ""
        if isinstance(mv, float) and isinstance(pv, float) and math.isfinite(mv) and math.isfinite(pv):
            if abs(pv) > 1e-9:
                ratio = f"{mv / pv:.2f}"
            ok = "yes" if abs(mv - pv) <= TOLERANCE * abs(pv) else "no"
        elif isinstance(mv, str):
            ok = "yes" if mv == pv else "no"
        rows.append(f"| {k} | {_fmt(mv)} | {'' if pv is None else _fmt(pv)} | {ratio} | {ok} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=None, help="PX4 SITL build (else SWARMLIFT_PX4)")
    ap.add_argument("--only", choices=("model", "px4"), default=None)
    ap.add_argument("--json", default=None, help="write both metric dicts here")
    ap.add_argument("--model-param", action="append", default=[], metavar="NAME=VALUE",
                    help="PARAM_SET on the model before the flight (tuning experiments; repeatable)")
    ap.add_argument("--traces", default=None, help="save each flight's truth trace (npz) in this folder")
    ap.add_argument("--px4-json", default=None, help="reuse PX4 metrics from an earlier --json (tuning the model)")
    ap.add_argument("--flights", nargs="+", choices=("free", "load", "force"), default=None,
                    help="fly only these (default: all three)")
    a = ap.parse_args(argv)
    tr = Path(a.traces) if a.traces else None
    params = {}
    for item in a.model_param:
        name, _, val = item.partition("=")
        try:
            params[name.strip()] = float(val)
        except ValueError:
            ap.error(f"--model-param {item!r}: expected NAME=VALUE with a number")
    model = run("model", traces=tr, params=params, which=a.flights) if a.only != "px4" else None
    if a.px4_json:
        px4 = json.loads(Path(a.px4_json).read_text())["px4"]
    else:
        px4 = run("px4", a.px4, traces=tr, which=a.flights) if a.only != "model" else None
    if a.json:
        Path(a.json).write_text(json.dumps({"model": model, "px4": px4}, indent=1) + "\n")
    print(table(model if model is not None else px4, px4 if model is not None else None))
    for name, r in (("model", model), ("px4", px4)):
        if r:
            print(name, " ".join(f"{k}={v:.1f}" for k, v in r.items() if k.startswith("wall")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
