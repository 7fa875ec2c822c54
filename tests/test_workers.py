"""Flight stacks in worker processes (swarmlift/stacks.py): the same flight, bit for bit."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mission import MISSION_DIR
from mission.loader import load_mission, parse_mission
from swarmlift.fly import fly
from swarmlift.stacks import resolve_workers, robot_groups, usable_cores

WALL = ("wall_time_s", "realtime_factor", "out_dir")


def _mission():
    """unplug_and_play (4 robots) with its release moved into the first seconds (an event told
    to a stack in a worker) and a lossy, late link (the workers' writes must cross it at the
    clock of the tick they were made in)."""
    data = load_mission(MISSION_DIR / "unplug_and_play.yaml").model_dump(mode="json", by_alias=True,
                                                                          exclude_unset=True)
    data["events"] = [{"type": "release", "t_s": 1.0, "robot": 4}]
    data["robots"]["defaults"]["link_model"] = {"loss": 0.05, "latency_s": 0.03, "jitter_s": 0.01}
    return parse_mission(data)


def _flight(workers, duration_s=2.0):
    s = fly(_mission(), duration_s=duration_s, workers=workers)
    return {k: v for k, v in s.items() if k not in WALL}


def test_one_and_two_stack_workers_fly_the_in_process_flight_bit_for_bit():
    one = _flight(1)
    assert "error" not in one and one["sim_time_s"] == pytest.approx(2.0, abs=0.03)
    assert any(e["type"] == "stack" and e["robot"] == 4 for e in one["events"])      # the workers' own events come back
    for w in (2, 3):
        assert json.dumps(_flight(w), sort_keys=True) == json.dumps(one, sort_keys=True), w


def test_a_flight_that_ends_on_done_ends_at_the_same_tick_with_workers(tmp_path):
    """carry_short stops once every stack has reported done for DONE_HOLD_S: with a stack worker
    the samples taken after the overlapped physics must stop it at the same tick, with the same
    recording."""
    m = load_mission(MISSION_DIR / "carry_short.yaml")
    one = fly(m, out_dir=tmp_path / "w1", workers=1)
    two = fly(m, out_dir=tmp_path / "w2", workers=2)
    done = [e for e in one["events"] if e["type"] == "mission_complete"]
    assert len(done) == 1 and one["sim_time_s"] < m.duration_s - 5.0
    assert {k: v for k, v in two.items() if k not in WALL} == {k: v for k, v in one.items() if k not in WALL}
    assert (tmp_path / "w2" / "timeseries.csv").read_bytes() == (tmp_path / "w1" / "timeseries.csv").read_bytes()


def test_ctrl_c_during_the_physics_still_collects_the_workers_ticks():
    """Interrupted while the workers step (their writes not yet on the pipes): the same report."""
    from sim.swarm import SimulatedSwarm

    def interrupting(m, seed, *, gui=False):
        sw = SimulatedSwarm.lockstep(m, seed, gui=gui)
        physics = sw.end_tick

        def end_tick():
            if sw.t_s >= 1.0:
                raise KeyboardInterrupt
            physics()
        sw.end_tick = end_tick
        return sw
    runs = [{k: v for k, v in fly(_mission(), duration_s=3.0, workers=w, make_swarm=interrupting).items()
             if k not in WALL} for w in (1, 2)]
    assert runs[0]["interrupted"] is True and runs[0]["sim_time_s"] == pytest.approx(1.0, abs=0.03)
    assert json.dumps(runs[1], sort_keys=True) == json.dumps(runs[0], sort_keys=True)


def test_groups_and_core_count():
    assert robot_groups(7, 3) == [[1, 2, 3], [4, 5], [6, 7]]
    assert robot_groups(2, 2) == [[1], [2]]
    assert resolve_workers(5, 3) == 4                     # this process + at most one worker per robot
    assert resolve_workers("auto", 500) == usable_cores() >= 1
    for bad in (0, -1, "two", 1.5, True):
        with pytest.raises(ValueError, match="workers must be"):
            resolve_workers(bad, 3)


def test_cli_workers_option():
    from swarmlift.fly_cmd import _workers
    from swarmlift.options import OptionError
    assert (_workers("1"), _workers("4"), _workers("auto")) == (1, 4, "auto")
    for bad in ("0", "-2", "two", "1.5", ""):
        with pytest.raises(OptionError, match=r"--workers .*expected an integer >= 1 or 'auto'"):
            _workers(bad)


def _interrupt_mid_recv(monkeypatch, signum, at_s=1.0, times=1):
    """A swarm factory that, from `at_s` on, has this process signalled between a worker reply's
    length header and its body (where a Ctrl-C / SIGTERM lands inside Connection.recv), the
    first `times` replies read."""
    import multiprocessing.connection as mpc
    import os
    import signal
    from sim.swarm import SimulatedSwarm
    parent, armed, fired = os.getpid(), [False], []
    read = mpc.Connection._recv

    def recv_part(self, size, *a):
        buf = read(self, size, *a)
        if armed[0] and len(fired) < times and size == 4 and os.getpid() == parent:
            fired.append(size)
            os.kill(parent, signum)          # the handler runs here, the body still unread
        return buf
    monkeypatch.setattr(mpc.Connection, "_recv", recv_part)

    def make(m, seed, *, gui=False):
        sw = SimulatedSwarm.lockstep(m, seed, gui=gui)
        physics = sw.end_tick

        def end_tick():
            physics()
            armed[0] = sw.t_s >= at_s
        sw.end_tick = end_tick
        return sw
    return make, fired


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_a_signal_inside_a_worker_reply_ends_the_flight_cleanly(monkeypatch, signame):
    """Ctrl-C (or SIGTERM, which `swarmlift fly` turns into one) arriving while a worker's reply is
    half read: the flight ends as interrupted at that tick with every robot's status, no hang, no
    error, no worker left; the report equals the in-process flight interrupted at the same tick."""
    import multiprocessing as mp
    import signal
    sig = getattr(signal, signame)
    old = signal.getsignal(sig)
    if sig == signal.SIGTERM:
        def stop(signum, frame):
            raise KeyboardInterrupt(f"signal {signum}")
        signal.signal(sig, stop)
    else:       # Python's own Ctrl-C, also at the C level (a library loaded earlier may have replaced it there)
        signal.signal(sig, signal.default_int_handler)
    old_alarm = signal.signal(signal.SIGALRM, lambda *a: (_ for _ in ()).throw(TimeoutError("flight hung")))
    signal.alarm(60)
    try:
        make, fired = _interrupt_mid_recv(monkeypatch, sig)
        two = fly(_mission(), duration_s=3.0, workers=2, make_swarm=make)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old_alarm)
        signal.signal(sig, old)
    assert fired and mp.active_children() == []
    assert two["interrupted"] is True and "error" not in two and len(two["robots"]) == 4
    t_stop = two["sim_time_s"]
    assert 1.0 <= t_stop <= 1.05

    from sim.swarm import SimulatedSwarm

    def at_same_tick(m, seed, *, gui=False):
        sw = SimulatedSwarm.lockstep(m, seed, gui=gui)
        begin = sw.begin_tick

        def begin_tick(tell):
            if sw.t_s >= t_stop - 1e-9:
                raise KeyboardInterrupt
            return begin(tell)
        sw.begin_tick = begin_tick
        return sw
    one = fly(_mission(), duration_s=3.0, workers=1, make_swarm=at_same_tick)
    strip = lambda s: {k: v for k, v in s.items() if k not in WALL}
    assert json.dumps(strip(two), sort_keys=True) == json.dumps(strip(one), sort_keys=True)


def test_ctrl_c_again_while_the_flight_winds_down_leaves_no_worker(monkeypatch):
    """Three Ctrl-Cs, each inside a worker's reply (the tick barrier, then the final statuses, then
    close): fly gives up the report (KeyboardInterrupt), does not hang, and no worker is left."""
    import multiprocessing as mp
    import signal
    kills, kill = [], mp.process.BaseProcess.kill
    monkeypatch.setattr(mp.process.BaseProcess, "kill", lambda p: kills.append(p.pid) or kill(p))
    # Python's own Ctrl-C: a process started in the background (`cmd &`, nohup, CI) inherits SIGINT
    # ignored, and Python then installs no handler; the one found is put back at the end
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    old_alarm = signal.signal(signal.SIGALRM, lambda *a: (_ for _ in ()).throw(TimeoutError("flight hung")))
    signal.alarm(60)
    try:
        make, fired = _interrupt_mid_recv(monkeypatch, signal.SIGINT, times=3)
        with pytest.raises(KeyboardInterrupt):
            fly(_mission(), duration_s=3.0, workers=3, make_swarm=make)
        after = signal.getsignal(signal.SIGINT)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old_alarm)
        signal.signal(signal.SIGINT, old_int)
    assert len(fired) == 3 and mp.active_children() == []
    assert kills == []                      # each worker saw its pipe close and ended by itself
    assert after is signal.default_int_handler     # fly restored the handler it found


def test_workers_end_when_their_parent_is_killed(tmp_path):
    """SIGKILL of the flying process (no clean-up runs): its stack workers see their pipes close
    and exit within seconds instead of waiting forever."""
    import os
    import subprocess
    import sys
    import time
    from pathlib import Path
    script = tmp_path / "fly.py"
    script.write_text("import sys\nsys.path.insert(0, sys.argv[1])\nfrom tests.test_workers import _mission\n"
                      "from swarmlift.fly import fly\nfly(_mission(), duration_s=600.0, workers=3)\n")
    root = str(Path(__file__).resolve().parents[1])
    proc = subprocess.Popen([sys.executable, str(script), root], env={**os.environ, "PYTHONPATH": root},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")

    def running(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(kids) < 2 and proc.poll() is None:
            time.sleep(0.2)
            kids = [int(x) for x in children.read_text().split()]
        assert len(kids) == 2, "no two workers started"
        time.sleep(1.0)                     # flying
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(map(running, kids)):
            time.sleep(0.1)
        left = [k for k in kids if running(k)]
        assert left == [], f"workers {left} outlived their parent"
    finally:
        if proc.poll() is None:
            proc.kill()
        for k in kids:                      # never leave one behind, even when the test fails
            if running(k):
                os.kill(k, 9)


class _FailingEvents:
    """A stand-in stack whose on_event raises (status: its robot number)."""

    def __init__(self, mission, k, tap):
        self.k = k
        self.status = k

    def on_event(self, ev):
        raise ValueError(f"robot {self.k} cannot take {ev!r}")

    def close(self):
        pass


def test_an_error_in_an_interrupted_ask_is_raised_by_the_next_reply(monkeypatch):
    """Ctrl-C while waiting for a worker's answer to an event it fails on: that reply is skipped
    when the next ask is read (the pipe stays in step) and its error is raised then, not dropped;
    the ask after that is answered normally."""
    from protocol.transport import MemoryTransport
    from swarmlift.stacks import WorkerStacks
    pipes = [MemoryTransport.pair()[0] for _ in range(2)]
    stacks = WorkerStacks(None, _FailingEvents, pipes, processes=2)
    try:
        wait, armed = WorkerStacks._wait, [True]

        def interrupted_once(self, w):
            if armed[0]:
                armed[0] = False
                raise KeyboardInterrupt
            wait(self, w)
        monkeypatch.setattr(WorkerStacks, "_wait", interrupted_once)
        with pytest.raises(KeyboardInterrupt):
            stacks.on_event(2, "release")
        with pytest.raises(ValueError, match=r"^robot 2 cannot take 'release'$"):
            stacks.statuses()
        assert stacks.statuses() == [1, 2]
    finally:
        stacks.close()


def _same(a, b) -> bool:
    """Equal as a stack sees it: the same type, and for arrays the same dtype, shape, bytes, order
    and writeability (what numba types and what the stack reads)."""
    if isinstance(a, np.ndarray):
        return (type(b) is np.ndarray and a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
                and b.flags.c_contiguous and b.flags.writeable)
    if isinstance(a, float) and a != a:
        return type(b) is float and b != b
    return type(a) is type(b) and a == b


def _frames_equal(xs, ys) -> int:
    """Number of fields compared; asserts every frame equal field by field."""
    import dataclasses
    assert len(xs) == len(ys)
    n = 0
    for x, y in zip(xs, ys):
        assert type(x) is type(y)
        for f in dataclasses.fields(x):
            u, v = getattr(x, f.name), getattr(y, f.name)
            if dataclasses.is_dataclass(u):
                assert type(u) is type(v)
                for g in dataclasses.fields(u):
                    assert _same(getattr(u, g.name), getattr(v, g.name)), (f.name, g.name)
                    n += 1
            else:
                assert _same(u, v) if u is not None else v is None, f.name
                n += 1
    return n


def test_packed_frames_are_the_pickled_frames_field_by_field():
    """pack_frames -> pipe -> unpack_frames gives a worker what pickled frames gave it: real
    frames of a 6-robot flight's first ticks (LiDAR scans, camera hits and misses, load cells), a
    perception dropout's frame (load cell only), and anything else (a float32 array) pickled as is."""
    import pickle
    import sys
    from dataclasses import replace
    from pathlib import Path

    from protocol.messages import LidarScan
    from sim.swarm import SimulatedSwarm
    from swarmlift.stacks import pack_frames, unpack_frames
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import bench_scale
    m = bench_scale.scale_mission(6)
    sw = SimulatedSwarm.lockstep(m, m.seed)
    try:
        fields, misses, points = 0, 0, 0
        for tick in range(60):
            tk = sw.begin_tick()
            sw.end_tick()
            if tk.frames is None:
                continue
            frames = list(tk.frames)
            if tick == 10:
                frames[2] = replace(frames[2], lidar=None, payload=None)
            old = pickle.loads(pickle.dumps(frames))
            packed = pickle.loads(pickle.dumps(pack_frames(frames[1:5])))
            assert packed[0] == "packed"
            fields += _frames_equal(old[1:5], unpack_frames(packed))
            misses += sum(not f.payload.detected for f in frames if f.payload is not None)
            points += sum(len(f.lidar.points_m) for f in frames if f.lidar is not None)
        assert fields > 60 * 4 * 8 and points > 0 and misses > 0, (fields, points, misses)
        odd = list(tk.frames)
        odd[0] = replace(odd[0], lidar=LidarScan(1.0, np.zeros((2, 3), np.float32)))
        packed = pack_frames(odd)
        assert packed[0] == "frames"
        _frames_equal(pickle.loads(pickle.dumps(odd)), unpack_frames(pickle.loads(pickle.dumps(packed))))
    finally:
        sw.close()


def _fault_mission():
    """_mission() with a link loss, a link degradation, a perception dropout and a motor failure
    on top of its release (a forced gripper at 2 s: the frames sampled ahead of that tick do not
    stand)."""
    data = _mission().model_dump(mode="json", by_alias=True, exclude_unset=True)
    data["events"] += [{"type": "link_loss", "t_s": 0.5, "robot": 2, "duration_s": 0.6},
                       {"type": "link_degrade", "t_s": 0.3, "robot": 1, "duration_s": 1.0,
                        "link_model": {"loss": 0.3, "latency_s": 0.08}},
                       {"type": "perception_dropout", "t_s": 0.4, "robot": 3, "duration_s": 1.2},
                       {"type": "motor_failure", "t_s": 2.2, "robot": 1, "motor": 2}]
    return parse_mission(data)


def test_frames_sampled_in_the_workers_fly_the_in_process_flight_with_faults(monkeypatch):
    """With stack workers the frames are sampled there (none in this process), ahead of each tick;
    a sample whose inputs changed before the tick (the forced gripper) is taken again: the flight
    with a link loss, a link degradation, a perception dropout and a motor failure is the
    in-process one bit for bit, for 2 and 3 processes."""
    import os

    import swarmlift.stacks as stacks_mod
    from sim.sensors.suite import SensorSuite
    parent, here, verdicts = os.getpid(), [], []
    sample, same = SensorSuite.sample, stacks_mod.same_inputs

    def counted(self, *a, **kw):
        if os.getpid() == parent:
            here.append(1)
        return sample(self, *a, **kw)

    def judged(*a):
        verdicts.append(same(*a))
        return verdicts[-1]
    monkeypatch.setattr(SensorSuite, "sample", counted)
    monkeypatch.setattr(stacks_mod, "same_inputs", judged)
    strip = lambda s: {k: v for k, v in s.items() if k not in WALL}    # noqa: E731
    one = strip(fly(_fault_mission(), duration_s=3.0, workers=1))
    ticks = len(here)
    types = {e["type"] for e in one["events"]}
    assert {"link_loss", "link_degrade", "perception_dropout", "motor_failure", "gripper_forced"} <= types
    assert ticks == 151
    for w in (2, 3):
        here.clear()
        verdicts.clear()
        assert json.dumps(strip(fly(_fault_mission(), duration_s=3.0, workers=w)), sort_keys=True) == \
            json.dumps(one, sort_keys=True), w
        assert here == []                                   # no frame sampled in this process
        assert verdicts.count(False) >= 1 and verdicts.count(True) >= ticks - 5, (w, verdicts.count(False))


def _scale_swarm_after(ticks: int):
    """tools/bench_scale's 6-robot lockstep swarm after `ticks` ticks (the caller closes it)."""
    import sys
    from pathlib import Path

    from sim.swarm import SimulatedSwarm
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import bench_scale
    m = bench_scale.scale_mission(6)
    sw = SimulatedSwarm.lockstep(m, m.seed)
    try:
        for _ in range(ticks):
            sw.begin_tick()
            sw.end_tick()
    except BaseException:
        sw.close()
        raise
    return sw


def test_a_sample_undone_draws_the_same_frames_and_same_inputs_sees_every_field():
    """SensorSuite.checkpoint / restore: the sample after a restore is the one undone, field by
    field (and the next one differs: the stream moved on); same_inputs is True for a copy and False
    for a change in any field the suite reads."""
    import copy
    from dataclasses import replace

    from sim.sensors.suite import same_inputs
    from sim.swarm import sensor_frames
    sw = _scale_swarm_after(30)
    try:
        suite = sw.sense_elsewhere()
        assert suite is sw.sensors and sw.begin_tick().frames is None
        sw.end_tick()
        inputs = sw.sense_ahead()
        assert inputs is not None
        cp = suite.checkpoint()
        a = sensor_frames(suite, inputs)
        suite.restore(cp)
        b = sensor_frames(suite, inputs)
        assert _frames_equal(a, b) > 6 * 10
        c = sensor_frames(suite, inputs)
        assert any(x.tension.tension_n != y.tension.tension_n for x, y in zip(b, c))
        st, est = inputs.truth, inputs.estimates
        assert same_inputs(st, est, copy.deepcopy(st), copy.deepcopy(est))
        nan = replace(st, robot_pos_m=st.robot_pos_m.copy())
        nan.robot_pos_m[0, 0] = np.nan
        assert same_inputs(nan, est, copy.deepcopy(nan), est)          # NaN by its bits
        for name in ("robot_pos_m", "robot_quat_xyzw", "payload_pos_m", "payload_quat_xyzw", "hook_pos_m",
                     "tension_n"):
            v = getattr(st, name).copy()
            v.flat[0] = np.nextafter(v.flat[0], np.inf)
            assert not same_inputs(st, est, replace(st, **{name: v}), est), name
        assert not same_inputs(st, est, replace(st, attached=~st.attached), est)
        assert not same_inputs(st, est, replace(st, t_s=st.t_s + 0.02), est)
        q = est.quaternion_wxyz.copy()
        q[0, 0] = -q[0, 0]
        assert not same_inputs(st, est, st, est._replace(quaternion_wxyz=q))
        assert not same_inputs(st, est, st, None)
    finally:
        sw.close()


def test_begin_tick_takes_the_snapshot_sent_ahead_only_while_the_world_is_unchanged():
    """The truth sense_ahead snapshots after the physics is the next begin_tick's (one object)
    while nothing touched the world, every field equal to a fresh World.state(); a gripper opened
    in between (World.version moved) gives a fresh snapshot that shows the cable released."""
    import dataclasses
    sw = _scale_swarm_after(30)
    try:
        sw.sense_elsewhere()
        for _ in range(2):
            sw.begin_tick()
            sw.end_tick()
        ahead = sw.sense_ahead()
        fresh = sw.world.state()
        tk = sw.begin_tick()
        assert tk.truth is ahead.truth and tk.sense is not None and tk.sense.inputs.truth is ahead.truth
        n = 0
        for f in dataclasses.fields(fresh):
            u, v = getattr(fresh, f.name), getattr(tk.truth, f.name)
            assert (u == v if not isinstance(u, np.ndarray) else _same(u, v)), f.name
            n += 1
        assert n == 15
        sw.end_tick()
        ahead = sw.sense_ahead()
        assert bool(ahead.truth.attached[2])
        sw.world.release_cable(2)
        tk = sw.begin_tick()
        assert tk.truth is not ahead.truth and not bool(tk.truth.attached[2]) and bool(ahead.truth.attached[2])
    finally:
        sw.close()


def test_packed_sample_inputs_are_the_inputs_field_by_field():
    """pack_inputs -> pipe -> unpack_inputs: every field of the truth and of the estimates with
    the same type, dtype, shape, bytes (NaN too), C order and writeability; no estimates and a
    state without thrust_saturated come back as they went."""
    import dataclasses
    import pickle
    from dataclasses import replace

    from sim.swarm import SenseInputs
    from swarmlift.stacks import pack_inputs, unpack_inputs
    sw = _scale_swarm_after(10)
    try:
        sw.sense_elsewhere()
        inputs = sw.sense_ahead()
    finally:
        sw.close()
    inputs.truth.robot_vel_m_s[2, 1] = np.nan
    odd = SenseInputs(replace(inputs.truth, thrust_saturated=None), None)
    for x in (inputs, odd):
        y = unpack_inputs(pickle.loads(pickle.dumps(pack_inputs(x), protocol=pickle.HIGHEST_PROTOCOL)))
        n = 0
        for f in dataclasses.fields(x.truth):
            u, v = getattr(x.truth, f.name), getattr(y.truth, f.name)
            assert _same(u, v) if u is not None else v is None, f.name
            n += 1
        assert n == 15
        if x.estimates is None:
            assert y.estimates is None
        else:
            assert type(y.estimates) is type(x.estimates)
            for u, v in zip(x.estimates, y.estimates):
                assert _same(u, v)


def test_raycast_frames_stay_in_this_process():
    """A raycast LiDAR casts its rays in this process's PyBullet: sense_elsewhere declines and the
    swarm keeps sampling its own frames (the workers then get them packed, as before)."""
    from sim.swarm import SimulatedSwarm
    data = _mission().model_dump(mode="json", by_alias=True, exclude_unset=True)
    data.setdefault("sensors", {})["mode"] = "raycast"
    sw = SimulatedSwarm.lockstep(parse_mission(data))
    try:
        assert sw.sense_elsewhere() is None
        tk = sw.begin_tick()
        assert tk.sense is None and tk.frames is not None and len(tk.frames) == 4
        sw.end_tick()
        assert sw.sense_ahead() is None
    finally:
        sw.close()
