"""Cost of the MAVLink encode/decode path per vehicle per simulated second, in lockstep.

N VehicleEndpoints on MemoryTransports (default rates: the onboard profile), each with a
pymavlink peer that decodes all telemetry and streams one 50 Hz SET_POSITION_TARGET_LOCAL_NED
(acceleration mask, like the flight stack). Endpoints update at the autopilot rate (250 Hz).
The autopilot is a real AutopilotBank that is not stepped (its estimate() cost is included;
physics is not). Prints milliseconds of process CPU time (time.process_time, robust to a busy machine) per vehicle per simulated second for the vehicle
side (endpoint.update) and the companion side (decode + setpoint encode).

    PYTHONPATH=. python tools/bench_mavlink.py [--vehicles 6 100] [--seconds 2]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mission.schema import Home
from sim.airframe import load_airframe
from sim.autopilot.bank import AutopilotBank
from sim.mavlink.endpoint import VehicleEndpoint
from sim.mavlink.transport import MemoryTransport


def bench(n: int, seconds: float, rate_hz: float = 250.0, setpoint_hz: float = 50.0) -> dict:
    af = load_airframe("quadrotor")
    bank = AutopilotBank(n, af, 1.0 / rate_hz, np.random.default_rng(0), np.ones(n), np.full(n, af.mass_kg),
                         0.02, 488.0)
    home = Home()
    eps, peers = [], []
    for i in range(n):
        veh, comp = MemoryTransport.pair()
        eps.append(VehicleEndpoint(i, bank, veh, home, gripper=lambda i, r: None))
        mav = mavlink.MAVLink(comp, srcSystem=200 + (i % 50), srcComponent=191)
        mav.robust_parsing = True
        peers.append((comp, mav))
    ticks = int(round(seconds * rate_hz))
    sp_every = int(round(rate_hz / setpoint_hz))
    t_vehicle = t_peer = 0.0
    rx_msgs = tx_bytes = 0
    for k in range(ticks):
        t = k / rate_hz
        c0 = time.process_time()
        for ep in eps:
            ep.update(t)
        c1 = time.process_time()
        for i, (comp, mav) in enumerate(peers):
            data = comp.read()
            tx_bytes += len(data)
            rx_msgs += len(mav.parse_buffer(data) or [])
            if k % sp_every == 0:
                mav.set_position_target_local_ned_send(int(t * 1000), i + 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3135,
                                                       0, 0, 0, 0, 0, 0, 0.1, -0.2, 0.05, 0, 0)
        c2 = time.process_time()
        t_vehicle += c1 - c0
        t_peer += c2 - c1
    accepted = sum(ep.stats.setpoints_accepted for ep in eps)
    per = 1e3 / (n * seconds)
    return {"n": n, "vehicle_ms": t_vehicle * per, "peer_ms": t_peer * per,
            "msgs_per_vehicle_s": rx_msgs / (n * seconds), "bytes_per_vehicle_s": tx_bytes / (n * seconds),
            "setpoints_accepted": accepted, "wall_s": t_vehicle + t_peer}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[6, 100])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per run")
    args = ap.parse_args(argv)
    print(f"{'vehicles':>8} {'vehicle ms/veh/s':>17} {'companion ms/veh/s':>19} {'msgs/veh/s':>11} "
          f"{'bytes/veh/s':>12} {'setpoints ok':>13} {'cpu s':>7}")
    for n in args.vehicles:
        r = bench(n, args.seconds)
        print(f"{r['n']:>8} {r['vehicle_ms']:>17.1f} {r['peer_ms']:>19.1f} {r['msgs_per_vehicle_s']:>11.0f} "
              f"{r['bytes_per_vehicle_s']:>12.0f} {r['setpoints_accepted']:>13} {r['wall_s']:>7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
