"""Lockstep determinism on real PX4 (docs/PX4.md "Determinism"): the frozen-world boot, the per-tick
TIMESYNC barrier, HIL_GPS sent after the step's answer, and the same seed flown twice (the defaults:
what repeats; with the quiescence barrier: every number). The barrier's frame handling, the boot and
the HIL_GPS order run against stand-ins without PX4; the flights skip (saying why) without
SWARMLIFT_PX4."""
from __future__ import annotations

import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M

from sim.mavlink.transport import UdpTransport
from sim.px4.barrier import TimesyncBarrier, strip_barrier_echoes
from tests.test_px4_support import free_robot_mission, px4_runtime_or_skip


def _mav():
    return M.MAVLink(None, srcSystem=1, srcComponent=1)


def test_strip_cuts_only_the_barrier_echoes():
    mav = _mav()
    hb = M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)
    ours = mav.timesync_encode(123456, -7).pack(mav)            # PX4's echo of barrier token -7
    stack = mav.timesync_encode(123456, 5_000_000).pack(mav)    # PX4's echo of a stack's request
    request = mav.timesync_encode(0, -8).pack(mav)              # a request (tc1 0) is not an echo
    lpn = M.MAVLink_local_position_ned_message(40, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3).pack(mav)
    out, tokens = strip_barrier_echoes(hb + ours + stack + request + lpn)
    assert tokens == {-7}
    assert out == hb + stack + request + lpn
    assert strip_barrier_echoes(hb + lpn) == (hb + lpn, set())
    assert strip_barrier_echoes(ours) == (b"", {-7})


def _echo_px4(sock: socket.socket, stop: threading.Event, seen: list) -> None:
    """A stand-in for PX4's receive thread: records every message, answers TIMESYNC requests
    (tc1 0) with tc1 = 99 after sending one telemetry frame."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = M.MAVLink(None)
    sock.settimeout(0.05)
    while not stop.is_set():
        try:
            data, addr = sock.recvfrom(65536)
        except socket.timeout:
            continue
        for m in parser.parse_buffer(data) or ():
            seen.append(m.get_type())
            if m.get_type() == "TIMESYNC" and m.tc1 == 0:
                sock.sendto(M.MAVLink_local_position_ned_message(40, 1.0, 2.0, -3.0, 0, 0, 0).pack(mav)
                            + mav.timesync_encode(99, m.ts1).pack(mav), addr)


def test_barrier_returns_after_the_echo_and_keeps_the_telemetry():
    px4 = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4.bind(("127.0.0.1", 0))
    stop, seen = threading.Event(), []
    th = threading.Thread(target=_echo_px4, args=(px4, stop, seen), daemon=True)
    th.start()
    udp = UdpTransport(0, px4.getsockname()[1])
    b = TimesyncBarrier(udp)
    try:
        mav = _mav()
        b.write(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0)
                .pack(mav))
        b.request()
        assert b.wait(time.monotonic() + 2.0)
        assert seen == ["SET_POSITION_TARGET_LOCAL_NED", "TIMESYNC"]     # the setpoint went first
        assert (b.syncs, b.timeouts) == (1, 0)
        msgs = _mav().parse_buffer(b.read()) or []
        assert [m.get_type() for m in msgs] == ["LOCAL_POSITION_NED"]     # held, echo cut out
        stop.set()
        th.join(1.0)
        b.request()                                                        # nobody answers now
        assert not b.wait(time.monotonic() + 0.05)
        assert (b.syncs, b.timeouts) == (1, 1)
    finally:
        stop.set()
        b.close()
        px4.close()


def test_a_barrier_round_without_an_echo_raises_naming_the_link():
    """sync_all (Px4Swarm's per-tick barrier): an answered round returns; a link whose PX4 does
    not echo within the time-out is a Px4LinkError naming it, the time and its counts."""
    import time

    from sim.px4.barrier import sync_all
    from sim.px4.bridge import Px4LinkError
    live, dead = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (live, dead):
        s.bind(("127.0.0.1", 0))
    stop, seen = threading.Event(), []
    th = threading.Thread(target=_echo_px4, args=(live, stop, seen), daemon=True)
    th.start()
    barriers = [TimesyncBarrier(UdpTransport(0, s.getsockname()[1])) for s in (live, dead)]
    names = ["robot 1's PX4 (instance 0)", "robot 2's PX4 (instance 1)"]
    try:
        sync_all(barriers[:1], 2.0, names[:1], 0.02)
        assert (barriers[0].syncs, barriers[0].timeouts) == (1, 0)
        t0 = time.monotonic()
        with pytest.raises(Px4LinkError, match=r"^TIMESYNC barrier at t=1\.250 s: no echo within 0\.2 s of wall time "
                           r"from robot 2's PX4 \(instance 1\) \(0 echoes, 1 time-outs so far\)$"):
            sync_all(barriers, 0.2, names, 1.25)
        assert 0.19 <= time.monotonic() - t0 < 1.5
        assert (barriers[0].syncs, barriers[0].timeouts) == (2, 0)       # the live link was still awaited
    finally:
        stop.set()
        th.join(1.0)
        for b in barriers:
            b.close()
        live.close()
        dead.close()


def _whole_seconds(x: float, tol_s: float = 0.02) -> bool:
    return abs(x - round(x)) <= tol_s


@pytest.mark.slow
def test_same_seed_twice_on_px4_repeats_the_flight():
    """Informational: the defaults (no quiescence barrier) are not deterministic (failed 2 of 10
    runs at load 6-25 on 2026-12-21); the gating check is the quiescence test below. One free robot (hover_short, cable not hooked), 10 s of the mission's time base (+ the
    PX4 allowance), seed 8, twice. The boot puts EKF2's home before t = 0: the stack leaves INIT
    within 1.1 s (6.9 s without the boot) and is in TRANSPORT by 10.5 s (15.4 s). Both runs: the
    same phases in the same order; the stack learns PX4's arming and mode from HEARTBEAT, which
    PX4 v1.12 sends at a fixed 1 Hz, so arming -> takeoff lasts 1 s and the take-off a whole number
    of seconds (to 0.02 s); run to run each phase time within 1.1 s (commander, navigator and the
    MAVLink sender are off the lockstep: docs/PX4.md "Determinism"); every summary number but the
    maximum tilt equal; the maximum tilt differs run to run (1.4 vs 2.7 deg seen at 1-min load
    5-10, 3.97 vs 5.10 deg at load 11; 3.53 deg in every run with the quiescence barrier), so each
    run is only held level, under 8 deg."""
    rt = px4_runtime_or_skip()
    from swarmlift.fly import fly
    from tools.bench_px4 import numbers, phases
    m = free_robot_mission(duration_s=10.0, seed=8)
    a = fly(m, None, autopilot="px4", px4=rt.root)
    b = fly(m, None, autopilot="px4", px4=rt.root)
    assert a.get("error") is None and b.get("error") is None
    pa, pb = phases(a), phases(b)
    assert [(r, t) for r, t, _ in pa] == [(r, t) for r, t, _ in pb]
    assert [t for _, t, _ in pa][:4] == ["init -> arming", "arming -> takeoff", "takeoff -> offboard_start",
                                         "offboard_start -> transport"]
    for run in (pa, pb):
        t = [x[2] for x in run]
        assert t[0] < 1.1 and t[3] < 10.5, run
        assert abs(t[1] - t[0] - 1.0) <= 0.02 and _whole_seconds(t[2] - t[1]), run
    assert all(abs(x[2] - y[2]) <= 1.1 for x, y in zip(pa, pb)), (pa, pb)
    na, nb = numbers(a), numbers(b)
    tilt = ".max_tilt_deg"
    assert na.keys() == nb.keys()
    assert {k: v for k, v in na.items() if k != tilt} == {k: v for k, v in nb.items() if k != tilt}
    assert max(na[tilt], nb[tilt]) < 8.0


def _fly_twice_with_quiescence(mission, rt, duration_s: float | None = None):
    """The same mission flown twice on PX4 with the quiescence barrier and PX4 on one CPU
    (sim/px4/quiescence.py), `duration_s` of its time base if given: the two summaries."""
    from swarmlift.fly import fly, px4_swarm_factory
    make = px4_swarm_factory(rt.root, quiescence=True)
    return [fly(mission, None, autopilot="px4", make_swarm=make, duration_s=duration_s) for _ in range(2)]


def _assert_same_summary(a: dict, b: dict) -> None:
    from tools.bench_px4 import numbers, phases
    assert a.get("error") is None and b.get("error") is None
    assert phases(a) == phases(b)                      # the same phase changes at the same times
    na, nb = numbers(a), numbers(b)
    assert na.keys() == nb.keys()
    assert {k: v for k, v in na.items() if na[k] != nb[k]} == {}


def test_same_seed_twice_with_quiescence_repeats_every_number():
    """One free robot, seed 8, 3.5 s of the mission (8.5 s with PX4's allowance: INIT, arming,
    take-off), twice with the quiescence barrier and PX4 on one CPU: every summary number (maximum
    tilt too) and every phase time equal. It failed before the strict check (two passes,
    sim/px4/quiescence.py): INIT left at 0.924 s in one flight and 0.044 s in the other (a 2026-12-21
    fresh-clone suite run), PX4's start-up one step later against its clock; before HIL_GPS moved
    behind the step's answer the boot's length differed by 27 steps."""
    rt = px4_runtime_or_skip()
    a, b = _fly_twice_with_quiescence(free_robot_mission(duration_s=10.0, seed=8), rt, duration_s=3.5)
    _assert_same_summary(a, b)
    from tools.bench_px4 import phases
    assert a["max_tilt_deg"] > 0.0 and [(t, round(x, 3)) for _, t, x in phases(a)] == [
        ("init -> arming", 0.924), ("arming -> takeoff", 1.924), ("takeoff -> offboard_start", 7.924)]


@pytest.mark.slow
def test_same_seed_twice_with_quiescence_repeats_hover_short():
    """hover_short (3 robots carrying the payload), seed 8, twice with the quiescence barrier and
    PX4 on one CPU: the same summary, every number (27 of 44 differed before HIL_GPS moved behind
    the step's answer). ~3 min wall per flight at 1-min load 6-19."""
    rt = px4_runtime_or_skip()
    from mission.loader import parse_mission, read_yaml
    from mission import MISSION_DIR
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d["seed"] = 8
    a, b = _fly_twice_with_quiescence(parse_mission(d), rt)
    _assert_same_summary(a, b)
    assert a["success"] is True


def _fake_px4(port: int, stop: threading.Event, skip: int, stamps: list, hold_s: float = 0.0,
              arrivals: list | None = None) -> None:
    """A stand-in for PX4's simulator module: connects to the bridge, ignores the first `skip`
    HIL_SENSORs (still booting), then answers each with HIL_ACTUATOR_CONTROLS at its stamp, after
    `hold_s` of wall time (PX4 running the step). `arrivals` gets (message type, PX4 clock when it
    was parsed, answered): the clock is the last HIL_SENSOR's stamp (PX4 sets it there),
    `answered` whether that step's answer had gone out."""
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    s.settimeout(0.005)
    mav, parser = M.MAVLink(None, srcSystem=1, srcComponent=1), M.MAVLink(None)
    seen, clock, due = 0, -1, []             # due: (wall time, stamp) of the answers still to send
    try:
        while not stop.is_set():
            while due and time.monotonic() >= due[0][0]:
                s.sendall(M.MAVLink_hil_actuator_controls_message(due.pop(0)[1], [0.0] * 16, 1, 1).pack(mav))
            try:
                data = s.recv(65536)
            except socket.timeout:
                continue
            if not data:
                return
            for m in parser.parse_buffer(data) or ():
                if m.get_type() == "HIL_SENSOR":
                    clock = int(m.time_usec)
                    stamps.append(clock)
                    seen += 1
                    if seen > skip:
                        due.append((time.monotonic() + hold_s, m.time_usec))
                if arrivals is not None:
                    arrivals.append((m.get_type(), clock, not due))
    finally:
        s.close()


def test_boot_runs_px4_clock_with_the_world_frozen():
    """Px4Bridge.boot against a stand-in PX4 (no SWARMLIFT_PX4 needed): the world neither steps nor
    draws, the flight's sensor stream is untouched, readiness is asked only once the instance
    answers, `settle_steps` follow it, and the first flight step is stamped one step after the boot."""
    import numpy as np

    from sim.px4.bridge import Px4Bridge, SimLink
    from sim.px4.hil import HilNoise, HilSensors
    from sim.px4.session import boot_rng, hil_rng
    from sim.world import World
    m = free_robot_mission(10.0, seed=8)
    inst = 37                                           # TCP 4597: no PX4 instance uses it (N <= 9)
    link = SimLink(inst)
    world = World(m, seed=8, autopilot=None)
    stop, stamps = threading.Event(), []
    th = threading.Thread(target=_fake_px4, args=(link.port, stop, 3, stamps), daemon=True)
    th.start()
    try:
        link.accept(5.0)
        flight = HilSensors(m.home, m.world.gravity_m_s2, hil_rng(8), HilNoise())
        bridge = Px4Bridge(world, [link], flight)
        t0, pos0 = world.t_s, world.state().robot_pos_m.copy()
        rng0 = flight.rng.bit_generator.state
        calls = []

        def ready() -> bool:
            calls.append(len(stamps))
            return len(calls) >= 5
        rep = bridge.boot(HilSensors(m.home, m.world.gravity_m_s2, boot_rng(8), HilNoise()), ready,
                          settle_steps=10, max_steps=500)
        assert world.t_s == t0 and np.array_equal(world.state().robot_pos_m, pos0)
        assert flight.rng.bit_generator.state == rng0
        assert rep.unanswered == [3] and rep.first_answer_us == [4000 + 3 * 4000]
        assert rep.steps == 3 + 5 + 10 and len(calls) == 5        # ready() only after the first answer
        assert stamps == [4000 * (k + 1) for k in range(rep.steps)]
        assert rep.ready_us == stamps[-1] - 10 * 4000
        bridge.step()                                             # the flight: world and PX4 clock move
        assert stamps[-1] == stamps[-2] + 4000 == bridge.offset_us + 4000
        assert world.t_s == pytest.approx(t0 + 0.004)
        with pytest.raises(RuntimeError, match="before the first step"):
            bridge.boot(flight, ready, settle_steps=1, max_steps=2)
    finally:
        stop.set()
        th.join(2.0)
        link.close()
        world.close()


def test_hil_gps_reaches_px4_after_the_step_it_samples_and_before_the_next():
    """Against a stand-in PX4 that takes 20 ms per step: every HIL_GPS arrives after PX4 answered
    the step whose stamp it carries (the boot's first excepted: PX4 has not answered yet) and
    before the next HIL_SENSOR, in the boot and in the flight, at the GNSS rate. (PX4 v1.12 sets its clock on HIL_SENSOR and publishes HIL_GPS as it
    parses it: a HIL_GPS behind its step's HIL_SENSOR reached EKF2 in that step or the next as
    wall timing fell, docs/PX4.md "Determinism".)"""
    from sim.px4.bridge import Px4Bridge, SimLink
    from sim.px4.hil import HilNoise, HilSensors
    from sim.px4.session import boot_rng, hil_rng
    from sim.world import World
    m = free_robot_mission(10.0, seed=8)
    link = SimLink(39)                                  # TCP 4599: no PX4 instance uses it (N <= 9)
    world = World(m, seed=8, autopilot=None)
    stop, stamps, arrivals = threading.Event(), [], []
    th = threading.Thread(target=_fake_px4, args=(link.port, stop, 0, stamps, 0.02, arrivals), daemon=True)
    th.start()
    try:
        link.accept(5.0)
        bridge = Px4Bridge(world, [link], HilSensors(m.home, m.world.gravity_m_s2, hil_rng(8), HilNoise()))
        bridge.boot(HilSensors(m.home, m.world.gravity_m_s2, boot_rng(8), HilNoise()), lambda: True,
                    settle_steps=bridge.gps_every, max_steps=100)
        for _ in range(bridge.gps_every + 1):
            bridge.step()
        bridge.step()                                   # the last HIL_GPS is followed by a HIL_SENSOR
        time.sleep(0.05)
        gps = [(i, clock, answered) for i, (kind, clock, answered) in enumerate(arrivals) if kind == "HIL_GPS"]
        assert len(gps) == 4 and link.stats.sent_gps == 4          # boot steps 0 and 25, flight steps 0 and 25
        assert [c for _, c, _ in gps] == [4000, 4000 * 26, bridge.offset_us + 4000, bridge.offset_us + 4000 * 26]
        for i, clock, answered in gps:
            # PX4 was done with the step (but the first: a booting PX4 is waited for one step only)
            assert answered or clock == 4000, (i, clock)
            assert arrivals[i + 1][:2] == ("HIL_SENSOR", clock + 4000), arrivals[i - 2: i + 2]
    finally:
        stop.set()
        th.join(2.0)
        link.close()
        world.close()


@pytest.mark.parametrize("skip, ready_after, expected", [
    (10_000, 0, r"after 20 boot steps \(0\.1 s of PX4 time\): instances \[38\] never answered a sensor step"),
    (0, 10_000, r"after 20 boot steps .*every instance answers, but robot 1 \(instance 38\): no home \(HOME_POSITION\)$"),
])
def test_a_boot_that_never_gets_ready_says_what_is_missing(skip, ready_after, expected):
    """Px4Bridge.boot against a stand-in PX4 that stays silent (or answers while ready() never
    holds): after max_steps a Px4LinkError that names what did not happen."""
    from sim.px4.bridge import Px4Bridge, Px4LinkError, SimLink
    from sim.px4.hil import HilNoise, HilSensors
    from sim.px4.session import boot_rng, hil_rng
    from sim.world import World
    m = free_robot_mission(10.0, seed=8)
    link = SimLink(38)                                  # TCP 4598: no PX4 instance uses it (N <= 9)
    world = World(m, seed=8, autopilot=None)
    stop = threading.Event()
    th = threading.Thread(target=_fake_px4, args=(link.port, stop, skip, []), daemon=True)
    th.start()
    try:
        link.accept(5.0)
        bridge = Px4Bridge(world, [link], HilSensors(m.home, m.world.gravity_m_s2, hil_rng(8), HilNoise()))
        with pytest.raises(Px4LinkError, match=expected):
            bridge.boot(HilSensors(m.home, m.world.gravity_m_s2, boot_rng(8), HilNoise()),
                        lambda: ready_after == 0, settle_steps=5, max_steps=20,
                        missing=lambda: "robot 1 (instance 38): no home (HOME_POSITION)")
    finally:
        stop.set()
        th.join(2.0)
        link.close()
        world.close()


def test_boot_missing_names_each_robot_and_what_it_lacks():
    """Px4Swarm's boot error text (sim/px4/swarm.boot_missing): per robot not ready, whether its
    link is silent, its EKF origin absent or not the mission's, its home absent."""
    from sim.px4.swarm import boot_missing
    home = (473977420, 85455940, 488000)
    names = [f"robot {k} (instance {k - 1})" for k in (1, 2, 3, 4)]
    text = boot_missing(names, [True, False, True, True], [home, None, None, (0, 0, 0)], [True, False, False, True],
                        home)
    assert text == ("robot 2 (instance 1): no MAVLink on its offboard link; "
                    "robot 3 (instance 2): no EKF origin (GPS_GLOBAL_ORIGIN), no home (HOME_POSITION); "
                    "robot 4 (instance 3): EKF origin (0, 0, 0) is not the mission's (473977420, 85455940, 488000)")
    assert boot_missing(names[:1], [True], [home], [True], home) == "every robot has its origin and home"



@pytest.mark.slow
def test_a_quiescent_boot_alone_repeats_the_phase_times():
    """One free robot, seed 8, twice with quiescence during the boot only (quiescence_flight
    "free"): every phase time equal (the defaults': 0.06 s apart), INIT left at the same step;
    the numbers may still differ (measured: max tilt 0.013 deg apart, docs/PX4.md "Determinism")."""
    rt = px4_runtime_or_skip()
    from swarmlift.fly import fly, px4_swarm_factory
    from tools.bench_px4 import phases
    make = px4_swarm_factory(rt.root, quiescence=True, quiescence_flight="free")
    m = free_robot_mission(duration_s=10.0, seed=8)
    a, b = (fly(m, None, autopilot="px4", make_swarm=make) for _ in range(2))
    assert a.get("error") is None and b.get("error") is None
    assert phases(a) == phases(b) and [t for _, t, _ in phases(a)][:1] == ["init -> arming"]
