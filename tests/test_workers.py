"""Flight stacks in worker processes (swarmlift/stacks.py): the same flight, bit for bit."""
from __future__ import annotations

import json

import pytest

from mission import MISSION_DIR
from mission.loader import load_mission, parse_mission
from swarmlift.fly import fly
from swarmlift.stacks import resolve_workers, robot_groups, usable_cores

WALL = ("wall_time_s", "realtime_factor")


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
