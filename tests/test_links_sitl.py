"""Both link implementations fly the simulated vehicle in real time over UDP with PX4 SITL's port
scheme (the vehicle sends first to the companion's udpin port), the world stepped against the
wall clock in a thread (like `swarmlift sitl`): once PymavlinkLink (udpin://), once MavsdkLink
(mavsdk+udpin://), the same sequence as the lockstep test (tests/test_links_sim.py).
"""
from __future__ import annotations

import socket
import threading
import time

import pytest

from flightstack.link import open_link

import test_links_sim as sim_test  # noqa: E402  (skips this module too when sim.world is absent)
from sim.mavlink.endpoint import VehicleEndpoint  # noqa: E402
from sim.mavlink.transport import UdpTransport  # noqa: E402

_world, fly_sequence, _check = sim_test._world, sim_test.fly_sequence, sim_test._check


class RealTimeSim(threading.Thread):
    """World + UDP endpoint stepped against the wall clock (like `swarmlift sitl`)."""

    def __init__(self, remote_port: int):
        super().__init__(daemon=True)
        self.m, self.w = _world()
        self.tr = UdpTransport(0, remote_port, name="sitl-0")
        self.ep = VehicleEndpoint(0, self.w.autopilot, self.tr, self.m.home, lambda i, release: None)
        self.stop_evt = threading.Event()
        self.lag_s = 0.0

    def run(self):
        steps = int(round(self.m.physics_rate_hz / 100))
        t0 = time.monotonic()
        while not self.stop_evt.is_set():
            self.ep.update(self.w.t_s)
            self.w.step(steps)
            ahead = self.w.t_s - (time.monotonic() - t0)
            self.lag_s = max(self.lag_s, -ahead)
            if ahead > 0:
                time.sleep(ahead)
        self.tr.close()
        self.w.close()


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.mark.timeout(240)
@pytest.mark.parametrize("scheme", ["udpin", "mavsdk+udpin"])
def test_real_time_udp_both_implementations_fly_the_simulated_vehicle(scheme):
    port = _free_port()
    link = open_link(f"{scheme}://127.0.0.1:{port}", 1)
    sim = RealTimeSim(port)
    sim.start()
    try:
        out = fly_sequence(link, time.monotonic, lambda: time.sleep(0.01), slack=3.0)
    finally:
        link.close()
        sim.stop_evt.set()
        sim.join(5.0)
    _check(out, lockstep=False)
    assert [txt for _, _, txt in link.status_texts][:2] == ["Armed by external command", "Takeoff complete"]
    assert sim.ep.stats.rx_bad_frames == 0 and sim.ep.stats.setpoints_accepted > 20
    assert sim.ep.stats.setpoints_rejected == 0, sim.ep.stats.rejected_reasons
