"""Cost of the MAVLink path of a lockstep flight, per vehicle per autopilot tick (CPU time).

N VehicleEndpoints on MemoryTransports, each with the flight stack's own PymavlinkLink on the
other end (open_link("memory://")), exactly as swarmlift.fly wires them: the link connects,
requests its streams (SET_MESSAGE_INTERVAL) and HOME_POSITION, then polls and sends one
acceleration setpoint (SET_POSITION_TARGET_LOCAL_NED, type_mask 3135) at the control rate.
Endpoints update once per control tick (50 Hz), as in swarmlift/fly.py (`--endpoint-hz 250`:
every autopilot tick, as `swarmlift sitl`). The autopilot is a real AutopilotBank that
is not stepped (its estimate() cost is included; physics is not). The first simulated second
(connection, stream requests) is not timed.

`--codec pymavlink` swaps the hand-packed telemetry frames and the link's frame scanner back
to pymavlink's own encoder/parser (MAVLink.send, parse_buffer) for a before/after comparison
of the codec alone. Prints process CPU time (time.process_time) per vehicle per endpoint tick.

    PYTHONPATH=. python tools/bench_mavlink.py [--vehicles 10 100] [--seconds 3] [--codec both]
"""
from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from flightstack.link import open_link
from protocol import wire as link_wire
from mission.schema import Home
from sim.airframe import load_airframe
from sim.autopilot.bank import AutopilotBank
from sim.mavlink.endpoint import VehicleEndpoint
from protocol.transport import MemoryTransport


@contextlib.contextmanager
def pymavlink_codec():
    """Temporarily encode/parse with pymavlink only (the codec before the hand-packed frames)."""
    saved = link_wire.Packer.send, link_wire.parse
    link_wire.Packer.send = lambda self, mav, fields: mav.send(self.cls(*fields))
    link_wire.parse = lambda mav, data, fast_ok=None: mav.parse_buffer(data) or []
    try:
        yield
    finally:
        link_wire.Packer.send, link_wire.parse = saved


def bench(n: int, seconds: float, rate_hz: float = 50.0, control_hz: float = 50.0, warmup_s: float = 1.0) -> dict:
    af = load_airframe("quadrotor")
    bank = AutopilotBank(n, af, 1.0 / rate_hz, np.random.default_rng(0), np.ones(n), np.full(n, af.mass_kg),
                         0.02, 488.0)
    home = Home()
    eps, links = [], []
    for i in range(n):
        veh, comp = MemoryTransport.pair()
        sysid = i % 250 + 1
        eps.append(VehicleEndpoint(i, bank, veh, home, gripper=lambda i, r: None, sysid=sysid))
        links.append(open_link("memory://", sysid, transport=comp))
    every = int(round(rate_hz / control_hz))
    warm = int(round(warmup_s * rate_hz))
    ticks = warm + int(round(seconds * rate_hz))
    t_vehicle = t_link = 0.0
    msgs0 = bytes0 = 0
    for k in range(ticks):
        if k == warm:
            t_vehicle = t_link = 0.0
            msgs0 = sum(ep.stats.tx_messages for ep in eps)
            bytes0 = sum(ep.stats.tx_bytes for ep in eps)
        t = k / rate_hz
        c0 = time.process_time()
        for ep in eps:
            ep.update(t)
        c1 = time.process_time()
        if k % every == 0:
            for link in links:
                link.poll(t)
                link.send_setpoint(t, acceleration_m_s2=(0.1, -0.2, 0.05))
        c2 = time.process_time()
        t_vehicle += c1 - c0
        t_link += c2 - c1
    n_ticks = n * (ticks - warm)
    sim_s = n * seconds
    ok = all(np.all(np.isfinite(link.telemetry.position_m)) for link in links)
    return {"n": n, "vehicle_us": t_vehicle / n_ticks * 1e6, "link_us": t_link / n_ticks * 1e6,
            "msgs_per_vehicle_s": (sum(ep.stats.tx_messages for ep in eps) - msgs0) / sim_s,
            "bytes_per_vehicle_s": (sum(ep.stats.tx_bytes for ep in eps) - bytes0) / sim_s,
            "setpoints_accepted": sum(ep.stats.setpoints_accepted for ep in eps), "telemetry_ok": ok,
            "cpu_s": t_vehicle + t_link}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[10, 100])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds timed per run")
    ap.add_argument("--codec", choices=["fast", "pymavlink", "both"], default="both")
    ap.add_argument("--endpoint-hz", type=float, default=50.0, help="endpoint updates per second (fly.py: 50)")
    args = ap.parse_args(argv)
    print(f"{'codec':>9} {'vehicles':>8} {'vehicle us/veh/tick':>20} {'link us/veh/tick':>17} "
          f"{'total ms/veh/s':>15} {'msgs/veh/s':>11} {'bytes/veh/s':>12} {'setpoints ok':>13} {'cpu s':>6}")
    codecs = ["pymavlink", "fast"] if args.codec == "both" else [args.codec]
    for n in args.vehicles:
        for codec in codecs:
            with (pymavlink_codec() if codec == "pymavlink" else contextlib.nullcontext()):
                r = bench(n, args.seconds, rate_hz=args.endpoint_hz)
            assert r["telemetry_ok"], "a link never received LOCAL_POSITION_NED"
            total = (r["vehicle_us"] + r["link_us"]) * args.endpoint_hz / 1e3
            print(f"{codec:>9} {r['n']:>8} {r['vehicle_us']:>20.1f} {r['link_us']:>17.1f} {total:>15.1f} "
                  f"{r['msgs_per_vehicle_s']:>11.0f} {r['bytes_per_vehicle_s']:>12.0f} "
                  f"{r['setpoints_accepted']:>13} {r['cpu_s']:>6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
