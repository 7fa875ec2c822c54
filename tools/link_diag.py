"""Per-tick link diagnostics of one lockstep flight of a grid (issue 13, docs/LINKS.md).

    PYTHONPATH=. python tools/link_diag.py GRID_YAML REPEAT OUT.npz [--duration S]
    PYTHONPATH=. python tools/link_diag.py --report OUT.npz [OUT2.npz ...]

Flies the grid's run `REPEAT` (its first method) as a campaign worker does and logs per tick
and robot: truth position/velocity, the stack's own state as read and as used (predicted), the
true sample time of its own state (LOCAL_POSITION_NED time_boot_ms: the simulated vehicle's clock
is the sim clock) and the stack's estimate of its age, the RTT estimate, the prediction horizon,
the disturbance estimate, the send time of the setpoint in force at the vehicle, the phase; the
contacts. --report prints: contacts, the used state's error against the truth when its setpoint
acts, the own-state age (true and estimated), the setpoint age at the vehicle, min separation.
Reads simulator internals (a tool, not the stack).
"""
import argparse
import math
import sys

if "--report" in sys.argv:
    sys.argv.remove("--report")
    import numpy as np
    for f in sys.argv[1:]:
        d = np.load(f)
        t = d["t"]
        n = d["pos"].shape[1]
        tr = t > 9.0
        # prediction quality: used state at t vs truth at t + uplink (approx: the horizon + 1 period ahead = when it acts)
        hor = d["hor"]
        ep, ev, el = [], [], []
        for k in np.nonzero(tr)[0]:
            for i in range(n):
                h = hor[k, i]
                j = k + int(round((h + 0.02) / 0.02)) - 1     # the tick at which the setpoint acts, less one period
                if j >= len(t) or not np.isfinite(d["upos"][k, i, 0]):
                    continue
                ep.append(np.linalg.norm(d["upos"][k, i] - d["pos"][j, i]))
                ev.append(np.linalg.norm(d["uvel"][k, i] - d["vel"][j, i]))
                el.append(np.linalg.norm(d["svel"][k, i] - d["vel"][k, i]))
        age_true = t[:, None] - d["sample_t"]
        sp_age = t[:, None] - d["sp_sent_t"]
        print(f, "collisions(robot-robot)", int(d["collisions"][:, 3].sum()) if len(d["collisions"]) else 0,
              "first", d["collisions"][0, 0] if len(d["collisions"]) else None)
        print("  used-state error vs truth when it acts: pos p50/p95 %.3f/%.3f m, vel p50/p95 %.3f/%.3f m/s" % (
            np.median(ep), np.percentile(ep, 95), np.median(ev), np.percentile(ev, 95)))
        print("  raw (unpredicted) velocity vs truth now: p50/p95 %.3f/%.3f" % (np.median(el), np.percentile(el, 95)))
        print("  true own-state age p50/p95/max %.3f/%.3f/%.3f s; stack's estimate p50 %.3f; rtt p50 %.3f; horizon p50/p95 %.3f/%.3f" % (
            np.nanmedian(age_true[tr]), np.nanpercentile(age_true[tr], 95), np.nanmax(age_true[tr]), np.nanmedian(d["age"][tr]),
            np.nanmedian(d["rtt"][tr]), np.nanmedian(hor[tr]), np.nanpercentile(hor[tr], 95)))
        print("  setpoint age at the vehicle p50/p95/max %.3f/%.3f/%.3f s" % (
            np.nanmedian(sp_age[tr]), np.nanpercentile(sp_age[tr], 95), np.nanmax(sp_age[tr])))
        dist = d["dist"][tr]
        print("  disturbance |d| p50 %.2f m/s^2 (horizontal %.2f)" % (np.nanmedian(np.linalg.norm(dist, axis=-1)),
                                                                      np.nanmedian(np.linalg.norm(dist[..., :2], axis=-1))))
        pos = d["pos"]
        sep = np.min([np.linalg.norm(pos[:, a] - pos[:, b], axis=-1) for a in range(n) for b in range(a + 1, n)], axis=0)
        print("  min separation after 5 s: %.3f m" % sep[t > 5].min())
    sys.exit(0)

import numpy as np

from swarmlift.campaign.grid import build_mission, expand, load_grid
from sim.swarm import SimulatedSwarm
from swarmlift.fly import memory_link_agent
from flightstack.link.pymavlink_link import _LPN_ID

ap = argparse.ArgumentParser()
ap.add_argument("grid")
ap.add_argument("repeat", type=int)
ap.add_argument("out")
ap.add_argument("--duration", type=float, default=None)
a = ap.parse_args()

g = load_grid(a.grid)
spec = [s for s in expand(g) if s.repeat == a.repeat][0]
m = build_mission(spec)
dur = a.duration or spec.duration_s
print("seed", spec.seed, "link", m.robot(1).link_model)
swarm = SimulatedSwarm.lockstep(m, spec.seed)
n = m.robot_count
agents = [memory_link_agent(m, k, swarm.companion_transport(k - 1)) for k in range(1, n + 1)]
sent = [[] for _ in range(n)]   # (send time, acc)
for i, ag in enumerate(agents):
    orig = ag.link.send_setpoint

    def wrap(now_s, *, _o=orig, _i=i, **kw):
        acc = kw.get("acceleration_m_s2")
        if acc is not None:
            sent[_i].append((now_s, np.asarray(acc, float).copy()))
            del sent[_i][:-60]
        _o(now_s, **kw)
    ag.link.send_setpoint = wrap


def tell(notice):
    return bool(agents[notice.robot - 1].on_event(notice.event))


bank = swarm.world.autopilot
stream = bank.commander.stream
n_ticks = int(math.ceil(dur * m.physics_rate_hz / swarm.steps_per_tick - 1e-9))
L = {k: [] for k in ("t", "pos", "vel", "spos", "svel", "upos", "uvel", "sample_t", "rtt", "sp_sent_t",
                     "sp_arr_t", "phase", "acc", "age", "arr_age", "dist", "hor")}
for tick in range(n_ticks):
    tk = swarm.begin_tick(tell)
    t = tk.t_s
    if tk.frames is not None:
        for ag, fr in zip(agents, tk.frames):
            ag.on_sensors(fr)
    for ag in agents:
        ag.step(t)
    tr = tk.truth
    L["t"].append(t)
    L["pos"].append(np.array(tr.robot_pos_m, float))
    L["vel"].append(np.array(tr.robot_vel_m_s, float))
    L["spos"].append(np.array([ag.link.telemetry.position_m for ag in agents]))
    L["svel"].append(np.array([ag.link.telemetry.velocity_m_s for ag in agents]))
    L["upos"].append(np.array([ag._obs.position_m if ag._obs is not None else np.full(3, np.nan) for ag in agents]))
    L["uvel"].append(np.array([ag._obs.velocity_m_s if ag._obs is not None else np.full(3, np.nan) for ag in agents]))
    L["sample_t"].append(np.array([ag.link._newest_ms.get(_LPN_ID, -1e9) / 1000.0 for ag in agents]))
    L["rtt"].append(np.array([ag.link.round_trip_s() for ag in agents]))
    spt = []
    for i in range(n):
        acc = np.asarray(stream.acc[i], float)
        best = [ts for ts, a in sent[i] if np.all(np.abs(a - acc) < 1e-4)]
        spt.append(best[-1] if best else np.nan)
    L["sp_sent_t"].append(np.array(spt))
    L["sp_arr_t"].append(np.array(stream.t_last, float).copy())
    L["phase"].append(np.array([ag.phase.value for ag in agents]))
    L["acc"].append(np.array(stream.acc, float).copy())
    L["age"].append(np.array([ag._delay.age_s for ag in agents]))
    L["arr_age"].append(np.array([ag._delay.arrival_age_s for ag in agents]))
    L["dist"].append(np.array([ag._delay.disturbance_m_s2 for ag in agents]))
    L["hor"].append(np.array([ag._delay.horizon_s(ag.link.round_trip_s()) for ag in agents]))
    swarm.end_tick()
st = swarm.status()
ce = np.array([(c.t_s, c.i, c.j, c.kind == "robot-robot") for c in st.collision_events]) if st.collision_events else np.zeros((0, 4))
print("collisions", st.collisions)
np.savez(a.out, **{k: np.array(v) for k, v in L.items()}, collisions=ce)
swarm.close()
