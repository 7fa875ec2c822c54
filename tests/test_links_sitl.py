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
import test_links_sim as sim_test  # noqa: E402  (skips this module too when sim.world is absent)

from flightstack.link import open_link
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


def test_sitl_runner_streams_frames_and_telemetry_and_applies_mission_events():
    """`swarmlift sitl`'s runner (SimulatedSwarm on UDP): sensor frames at sensors.rate_hz to the
    sensor ports, telemetry to the offboard ports, a link loss cuts robot 1's offboard link."""
    import json

    import numpy as np
    import yaml

    from mission import MISSION_DIR
    from mission.loader import parse_mission
    from protocol.messages import SensorFrame
    from swarmlift.sitl import SitlRunner

    d = yaml.safe_load((MISSION_DIR / "hover_short.yaml").read_text())
    d.update(sensors={"mode": "geometric", "rate_hz": 25.0},
             events=[{"type": "link_loss", "t_s": 0.0, "robot": 1, "duration_s": 0.1}])
    base = 30000 + _free_port() % 20000
    socks = {}
    for name, port in (("off1", base), ("off2", base + 1), ("sensor1", base + 1000)):
        socks[name] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        socks[name].bind(("127.0.0.1", port))
        socks[name].setblocking(False)
    runner = SitlRunner(parse_mission(d), base_port=base)
    try:
        rx = {k: [] for k in socks}
        for _ in range(50):                         # 0.2 s of 250 Hz autopilot ticks
            runner.step_tick()
            t = runner.swarm.t_s
            for k, s in socks.items():
                while True:
                    try:
                        rx[k].append((t, s.recv(65535)))
                    except BlockingIOError:
                        break
        summary = runner.summary()
    finally:
        runner.close()
        for s in socks.values():
            s.close()
    frames = [SensorFrame.from_json(data) for _, data in rx["sensor1"]]
    assert np.round([f.t_s for f in frames], 3).tolist() == [0.004, 0.044, 0.084, 0.124, 0.164]   # 25 Hz
    assert all(f.tension is not None and f.lidar is not None for f in frames)
    assert summary["sensor_frames_sent"] == 15 and summary["sim_time_s"] == pytest.approx(0.204)
    assert [(e["type"], e["robot"]) for e in summary["events"]] == [("link_loss", 1), ("link_restored", 1)]
    assert all(t > 0.1 for t, _ in rx["off1"]) and rx["off1"]          # nothing while the link was cut
    assert min(t for t, _ in rx["off2"]) < 0.02
    assert json.dumps(summary)                                          # the --summary file is plain JSON
