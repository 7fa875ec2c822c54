"""Bad input of every kind gets one clear line and exit 2 (issue 17): mission fields checked at
load time (airframes, link URLs, times, ranges), campaign grids, link URLs, and every command's
options; run folders never left half-written."""
from __future__ import annotations

import copy
import math

import pytest
import yaml

from mission import MISSION_DIR
from mission.loader import MissionError, parse_mission
from protocol.link_url import parse_link_url

BASE = yaml.safe_load((MISSION_DIR / "carry_short.yaml").read_text())


def _refused(d: dict) -> list[str]:
    with pytest.raises(MissionError) as exc:
        parse_mission(d)
    return str(exc.value).splitlines()


def _with(**edits) -> dict:
    d = copy.deepcopy(BASE)
    for path, value in edits.items():
        node = d
        *head, last = path.split("__")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    return d


# --- link URLs ---------------------------------------------------------------------------------

@pytest.mark.parametrize("url, fields", [
    ("memory://", ("memory", None, None)),
    ("udpin://0.0.0.0:14540", ("udpin", "0.0.0.0", 14540)),
    ("udp://:14550", ("udp", "", 14550)),
    ("udpout://vehicle-3.local:14557", ("udpout", "vehicle-3.local", 14557)),
    ("udpout://[::1]:14540", ("udpout", "::1", 14540)),
    ("serial:///dev/ttyUSB0:57600", ("serial", None, None)),
    ("mavsdk+udpin://0.0.0.0:14540", ("udpin", "0.0.0.0", 14540)),
    ("mavsdk+tcpout://10.0.0.2:5760", ("tcpout", "10.0.0.2", 5760)),
])
def test_good_link_urls_parse(url, fields):
    u = parse_link_url(url)
    assert (u.scheme, u.host, u.port) == fields
    assert u.mavsdk == url.startswith("mavsdk+")


@pytest.mark.parametrize("url, words", [
    ("tcp://127.0.0.1:5760", "unknown scheme 'tcp'"),
    ("http://x:1", "unknown scheme 'http'"),
    ("localhost:14540", "unknown scheme"),
    ("udpin://127.0.0.1", "needs host:port"),
    ("udpin://127.0.0.1:0", "port must be 1..65535, got 0"),
    ("udpin://127.0.0.1:65536", "port must be 1..65535, got 65536"),
    ("udpin://127.0.0.1:99999999999999999999", "port must be 1..65535"),
    ("udpin://127.0.0.1:-5", "port must be a number"),
    ("udpin://127.0.0.1:14x", "port must be a number"),
    ("udpin://256.1.1.1:14540", "'256.1.1.1' is not an IPv4 address"),
    ("udpout://bad_host!:14540", "is not a valid host name"),
    ("udpout://-a.b:14540", "is not a valid host name"),
    ("udpout://[zz::1]:14540", "is not an IPv6 address"),
    ("udpout://:14540", "udpout:// needs the remote host"),
    ("udpin://h:1/extra", "nothing may follow"),
    ("udpin://user@h:1", "expected host:port"),
    ("serial:///dev/ttyUSB0", "must be serial:///dev/DEVICE:BAUD"),
    ("serial:///dev/ttyUSB0:0", "baud rate must be a whole number 300..12000000, got '0'"),
    ("serial:///dev/ttyUSB0:fast", "baud rate"),
    ("serial://ttyUSB0:57600", "not a serial device path"),
    ("serial:///dev/../etc/passwd:57600", "not a serial device path"),
    ("memory://../x", "memory:// name"),
    ("mavsdk+memory://", "unknown scheme 'memory'"),
    ("udpin://127.0.0.1:14540 ", "no spaces or control characters"),
    ("udpin://\x00:1", "no spaces or control characters"),
    ("udpin://" + "a" * 600 + ":1", "link URL of 610 characters (at most 512)"),
])
def test_bad_link_urls_are_refused_in_one_line(url, words):
    with pytest.raises(ValueError) as exc:
        parse_link_url(url)
    msg = str(exc.value)
    assert words in msg and "\n" not in msg, msg


def test_open_link_uses_the_same_checks():
    from flightstack.link import open_link
    with pytest.raises(ValueError, match="port must be 0..65535, got 70000"):
        open_link("udpin://127.0.0.1:70000", 1)
    with pytest.raises(ValueError, match="not an IPv4 address"):
        open_link("udpout://1.2.3.999:14540", 1)


# --- mission fields checked at load time --------------------------------------------------------

@pytest.mark.parametrize("edits, line", [
    ({"robots__defaults__airframe": "hexacopter"},
     "robots.defaults.airframe: no airframe named 'hexacopter' (have ['quadrotor']"),
    ({"robots__defaults__airframe": "../urdf/quadrotor"}, "robots.defaults.airframe: must be a plain name"),
    ({"robots__defaults__link": "udpin://127.0.0.1:70000"}, "robots.defaults.link: link URL"),
    ({"robots__defaults__link": "carrier-pigeon://coop"}, "robots.defaults.link: link URL 'carrier-pigeon://coop': unknown scheme"),
    ({"controller__transport_start_s": 50.0},
     "controller.transport_start_s: the goals start after the mission ends (duration_s 50), got 50"),
    ({"world__wind__gusts": [{"t_s": 60.0, "duration_s": 2.0}]}, "world.wind.gusts[0].t_s: must be < duration_s (50), got 60"),
    ({"world__wind__gusts": [{"t_s": 5.0, "duration_s": 2.0, "amplitude_m_s": [500.0, 0, 0]}]},
     "world.wind.gusts[0].amplitude_m_s: must be within +-60 m/s per axis"),
    ({"world__wind__direction_deg": 7200.0}, "world.wind.direction_deg: must be within [-360, 360] degrees, got 7200"),
    ({"seed": -1}, "seed: must be a whole number 0..2^63-1 (numpy seeds are non-negative), got -1"),
    ({"home__alt_m": 1e9}, "home.alt_m: must be within [-500, 9000] m AMSL"),
    ({"controller__epoch_unix_s": -1.0}, "controller.epoch_unix_s: must be within [0, 4.10244e+09]"),
    ({"sensors__camera_noise_bearing_deg": 720.0}, "sensors.camera_noise_bearing_deg: must be <= 180 degrees"),
    ({"payload__size_m": [0.3, -0.3, 0.2]}, "payload.size_m: must be > 0 and <= 100 m per side"),
    ({"payload__start_m": [0.0, 0.0, -1.0]}, "payload.start_m: must be on or above the ground"),
    ({"goals": [{"type": "goto", "position_m": [1e300, 0.0, 2.0]}]}, "goals[0].position_m: must be within +-100000 m of home"),
    ({"events": [{"type": "release", "robot": 1, "t_s": 1e9}]}, "events[0].t_s: must be < duration_s (50.0), got 1000000000.0"),
])
def test_meaningless_missions_are_refused_naming_field_and_value(edits, line):
    lines = _refused(_with(**edits))
    assert any(line in x for x in lines), lines


def test_list_entries_are_named_by_their_own_field():
    d = copy.deepcopy(BASE)
    n = parse_mission(d).robot_count
    d["robots"] = dict(d["robots"], list=[{} for _ in range(n)])
    d["robots"].pop("count", None)
    d["robots"]["list"][1] = {"airframe": "nope", "link": "udpout://h:0"}
    lines = _refused(d)
    assert "robots.list[1].airframe: no airframe named 'nope'" in lines[0], lines
    assert lines[1].startswith("robots.list[1].link: link URL 'udpout://h:0': port must be 1..65535"), lines


def test_a_new_airframe_file_pair_is_accepted(tmp_path, monkeypatch):
    from mission import airframes
    (tmp_path / "quadrotor.yaml").write_text("x: 1\n")
    (tmp_path / "quadrotor.urdf").write_text("<robot/>\n")
    (tmp_path / "hexa.yaml").write_text("x: 1\n")          # numbers without a body: not an airframe
    monkeypatch.setattr(airframes, "AIRFRAME_DIR", tmp_path)
    assert airframes.airframe_names() == ["quadrotor"]
    (tmp_path / "hexa.urdf").write_text("<robot/>\n")
    assert airframes.airframe_names() == ["hexa", "quadrotor"]
    assert parse_mission(_with(robots__defaults__airframe="hexa")).robot(1).airframe == "hexa"


def test_shipped_missions_pass_the_new_checks():
    for f in sorted(MISSION_DIR.glob("*.yaml")):
        from mission.loader import load_mission
        m = load_mission(f)
        assert m.controller.transport_start_s < m.duration_s and math.isfinite(m.home.alt_m)


# --- campaign grids -----------------------------------------------------------------------------

def _grid(**over) -> dict:
    g = {"name": "g", "base_mission": copy.deepcopy(BASE), "repeats": 1,
         "factors": {"load": {"levels": [{"label": "3kg", "payload_mass_kg": 3.0}]}}}
    g.update(over)
    return g


@pytest.mark.parametrize("over, words", [
    ({"repeats": "ten"}, "repeats must be a whole number in [1, 100000], got 'ten'"),
    ({"repeats": 0}, "repeats must be a whole number"),
    ({"seed": 1.5}, "seed must be a whole number"),
    ({"duration_s": -3}, "duration_s must be a number"),
    ({"methods": "dissipative"}, "methods must be a non-empty list"),
    ({"methods": ["dissipative", "magic"]}, "unknown method 'magic'"),
    ({"kind": "x"}, "kind must be 'benchmark' or 'faults'"),
    ({"name": "../up"}, "name: must be 1..40 characters, no leading '.'"),
    ({"name": "a/b"}, "name: must not contain path separators"),
    ({"paper_ratio": {"cable": "big"}}, "paper_ratio must map names to numbers"),
    ({"factors": [1, 2]}, "factors must be a mapping"),
    ({"factors": {"f": {"levels": [{"label": "a/b", "payload_mass_kg": 3}]}}}, "factors.f.levels[0].label: must not contain"),
    ({"factors": {"f": {"levels": [{"label": "x", "payload_mass_kg": "heavy"}]}}},
     "factors.f.levels[0].payload_mass_kg: must be a number in [0.001, 5000], got 'heavy'"),
    ({"factors": {"f": {"levels": [{"label": "x", "capability_n": [19, 11]}]}}},
     "factors.f.levels[0].capability_n: must be [low, high] with 0 <= low <= high"),
    ({"factors": {"f": {"levels": [{"label": "x", "cable_uncertainty_m": math.nan}]}}}, "cable_uncertainty_m: must be a number"),
    ({"factors": {"f": {"levels": [{"label": "x", "random_fault": {"type": "meteor"}}]}}}, "random_fault: must be"),
    ({"factors": {"f": {"levels": [{"label": "x", "random_fault": {"type": "link_loss", "t_s": [5]}}]}}},
     "random_fault.t_s: must be [low, high]"),
    ({"factors": {"f": {"levels": [{"label": "x", "set": {"controller.max_speed_m_s": -1}}]}}},
     "controller.max_speed_m_s: must be > 0"),
    ({"factors": {"f": {"levels": [{"label": "x", "set": {"name.deeper": 1}}]}}}, "cannot apply this level"),
    ({"factors": {"f": {"levels": [{"label": "x", "events": [{"type": "release", "robot": 9, "t_s": 1}]}]}}},
     "events[0].robot: there are 3 robots, got 9"),
    ({"factors": {"f": {"levels": [{"label": "x"}, {"label": "x"}]}}}, "duplicate level labels"),
    ({"base_mission": None, "base_mission_file": 7}, "base_mission_file must be a file name"),
])
def test_bad_grids_are_refused_naming_the_knob(over, words):
    from swarmlift.campaign.grid import GridError, parse_grid
    g = _grid(**over)
    if g.get("base_mission") is None:
        g.pop("base_mission")
    with pytest.raises(GridError) as exc:
        parse_grid(g, "g.yaml")
    assert words in str(exc.value), str(exc.value)


def test_grid_naming_a_missing_mission_file(tmp_path):
    from swarmlift.campaign.grid import GridError, load_grid
    p = tmp_path / "g.yaml"
    p.write_text("name: g\nbase_mission_file: nowhere.yaml\nfactors: {f: {levels: [{label: a}]}}\n")
    with pytest.raises(GridError, match=r"base_mission_file .*nowhere\.yaml does not exist"):
        load_grid(p)


# --- every command: bad options and bad missions get exit 2 and one clear line -------------------
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from swarmlift.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
HOVER = str(MISSION_DIR / "hover_short.yaml")


def _run_cli(argv, capsys) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as e:            # argparse: unknown commands / options, wrong types
        rc = e.code
    err = capsys.readouterr().err
    return rc, err


@pytest.fixture
def files(tmp_path, monkeypatch):
    monkeypatch.delenv("SWARMLIFT_SIGNING_KEY", raising=False)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "long.key").write_text("ab" * 3000)
    (tmp_path / "runs_dir").mkdir()
    return tmp_path


BAD_INVOCATIONS = [
    (["frobnicate"], "invalid choice"),
    (["fly", "--warp"], "unrecognized arguments"),
    (["fly", "nope.yaml"], "no such mission file"),
    (["fly", HOVER, "--seed", "x"], "invalid int value"),
    (["fly", HOVER, "--seed", "-1"], "--seed: must be a whole number 0..2^63-1, got -1"),
    (["fly", HOVER, "--duration", "nan"], "--duration: must be > 0 and <= 36000, got nan"),
    (["fly", HOVER, "--duration", "inf"], "--duration: must be > 0"),
    (["fly", HOVER, "--out", "a_file"], "--out a_file: exists and is not a directory"),
    (["fly", HOVER, "--out", "a_file/sub"], "a_file is a file, not a directory"),
    (["fly", HOVER, "--out", "bad\x00name"], "--out: must be a directory path"),
    (["fly", HOVER, "--out", ""], "--out .: exists and is not an empty directory"),
    (["sitl", HOVER, "--speed", "0"], "--speed: must be > 0 and <= 1000, got 0.0"),
    (["sitl", HOVER, "--speed", "nan"], "--speed: must be > 0"),
    (["sitl", HOVER, "--base-port", "0"], "--base-port: must be 1..61503 (its ports reach +4032), got 0"),
    (["sitl", HOVER, "--base-port", "65000"], "--base-port: must be 1..61503"),
    (["sitl", HOVER, "--gcs-port", "70000"], "--gcs-port: must be 1..65535, got 70000"),
    (["sitl", HOVER, "--bind", "not-an-ip"], "--bind: must be an IPv4 address"),
    (["sitl", HOVER, "--seed", "-3"], "--seed: must be a whole number"),
    (["sitl", HOVER, "--duration", "-1"], "--duration: must be > 0, got -1.0"),
    (["sitl", HOVER, "--sensor-rate", "1e9"], "--sensor-rate: must be > 0 and <= 500"),
    (["sitl", HOVER, "--status-every", "-2"], "--status-every: must be >= 0"),
    (["sitl", HOVER, "--summary", "nowhere/x.json"], "--summary nowhere/x.json: folder nowhere does not exist"),
    (["sitl", HOVER, "--summary", "runs_dir"], "--summary runs_dir: is a directory"),
    (["sitl", HOVER, "--signing-key", "zz"], "--signing-key: not hex digits"),
    (["sitl", HOVER, "--signing-key", "ab" * 10], "--signing-key: 20 hex digits"),
    (["sitl", HOVER, "--signing-key-file", "missing.key"], "signing key file 'missing.key': No such file"),
    (["sitl", HOVER, "--signing-key-file", "runs_dir"], "signing key file 'runs_dir'"),
    (["sitl", HOVER, "--signing-key-file", "long.key"], "more than 4096 bytes"),
    (["sitl", HOVER, "--signing-key-file", "/dev/zero"], "more than 4096 bytes"),
    (["sitl", HOVER, "--command-source", "foo"], "--command-source 'foo': expected SYS:COMP"),
    (["sitl", HOVER, "--command-source", "300:1"], "system 1..255 (or k), component 0..255"),
    (["sitl", HOVER, "--command-source", "k:191:2"], "expected SYS:COMP"),
    (["agent", "--mission", HOVER, "--robot", "0"], "--robot must be 1..3, got 0"),
    (["agent", "--mission", HOVER, "--robot", "two"], "invalid int value"),
    (["agent", "--mission", HOVER, "--robot", "1", "--connect", "tcp://127.0.0.1:5760"],
     "--connect: link URL 'tcp://127.0.0.1:5760': unknown scheme 'tcp'"),
    (["agent", "--mission", HOVER, "--robot", "1", "--connect", "udpin://127.0.0.1:0"], "--connect: link URL"),
    (["agent", "--mission", HOVER, "--robot", "1", "--connect", "udpout://999.1.1.1:14540"], "not an IPv4 address"),
    (["agent", "--mission", HOVER, "--robot", "1", "--sensors", "udpout://h:1"], "--sensors must be udpin://host:port"),
    (["agent", "--mission", HOVER, "--robot", "1", "--sensors", "udpin://h:99999"], "--sensors: link URL"),
    (["agent", "--mission", HOVER, "--robot", "1", "--signing-key-file", "missing.key"], "signing key file"),
    (["agent", "--mission", HOVER, "--robot", "1", "--duration", "nan"], "--duration: must be > 0"),
    (["agent", "--mission", "nope.yaml", "--robot", "1"], "no such mission file"),
    (["fly", HOVER, "--autopilot", "px4", "--workers", "2"], "stack workers need the model autopilot"),
    (["fly", HOVER, "--px4-quiescence"], "--px4-quiescence needs --autopilot px4"),
    (["sitl", HOVER, "--autopilot", "px4", "--base-port", "15000"], "--base-port is not available with --autopilot px4"),
    (["sitl", HOVER, "--autopilot", "px4", "--bind", "0.0.0.0"], "--bind is not available with --autopilot px4"),
    (["sitl", HOVER, "--autopilot", "px4", "--sensor-rate", "10"], "--sensor-rate is not available with --autopilot"),
    (["sitl", HOVER, "--autopilot", "px4", "--command-source", "k:191"], "--command-source is not available with"),
    (["sitl", HOVER, "--autopilot", "px4", "--signing-key-file", "long.key"], "--signing-key-file is not available"),
    (["campaign", "--preset", "fig5_quick"], "invalid choice"),
    (["campaign", "nope.yaml"], "no such grid file"),
    (["campaign", str(MISSION_DIR / "campaigns" / "fig5_quick.yaml"), "--preset", "fig5"], "not both"),
    (["campaign", "--preset", "fig5", "--repeats", "0"], "--repeats: must be 1..100000, got 0"),
    (["campaign", "--preset", "fig5", "--workers", "-1"], "--workers: must be 0..1024"),
    (["campaign", "--preset", "fig5", "--duration", "0"], "--duration: must be > 0"),
    (["campaign", "--preset", "fig5", "--run-fn", "nomodule_xyz:f"], "--run-fn 'nomodule_xyz:f': cannot import"),
    (["campaign", "--preset", "fig5", "--run-fn", "os:no_such_fn"], "--run-fn 'os:no_such_fn': os has no no_such_fn"),
    (["campaign", "--preset", "fig5", "--run-fn", "justtext"], "--run-fn: must be 'module:function'"),
    (["campaign", "--preset", "fig5", "--dask", "not an address"], "--dask: must be a scheduler address"),
    (["campaign", "--preset", "fig5", "--out", "a_file"], "--out a_file: exists and is not a directory"),
    (["campaign", "--preset", "fig5", "--out", "fresh", "--report-only"], "--report-only: no fresh/runs.csv"),
    (["validate", "nope.yaml"], "no such mission file"),
    (["inspect", "runs_dir"], "no telemetry.rrd in runs_dir"),
]


@pytest.mark.parametrize("argv, words", BAD_INVOCATIONS, ids=[" ".join(a)[:60] for a, _ in BAD_INVOCATIONS])
def test_bad_invocations_exit_2_with_one_clear_line(argv, words, files, capsys):
    rc, err = _run_cli(argv, capsys)
    assert rc == 2, (rc, err)
    assert words in err and "Traceback" not in err, err
    if "invalid" not in words and "unrecognized" not in words:       # ours, not argparse's usage text
        first = [x for x in err.splitlines() if x.strip()]
        assert len(first) <= 2, err                                   # "cmd: file: invalid" + the problem
    assert not list(files.glob(".*partial*")) and not (files / "fresh").exists()
    assert sorted(p.name for p in files.iterdir()) == ["a_file", "long.key", "runs_dir"]   # nothing written


def test_every_command_gives_the_same_answer_for_a_bad_mission(files, capsys):
    """validate, fly, sitl, agent and a campaign grid built on the file refuse it with the same lines."""
    d = copy.deepcopy(BASE)
    d["robots"]["defaults"] = {"airframe": "hexacopter", "link": "udpin://127.0.0.1:70000"}
    d["controller"]["transport_start_s"] = 80.0
    bad = files / "bad.yaml"
    bad.write_text(yaml.safe_dump(d))
    grid = files / "grid.yaml"
    grid.write_text("name: g\nbase_mission_file: bad.yaml\nfactors: {f: {levels: [{label: a}]}}\n")
    expected = ["robots.defaults.airframe: no airframe named 'hexacopter'",
                "robots.defaults.link: link URL 'udpin://127.0.0.1:70000': port must be 1..65535, got 70000",
                "controller.transport_start_s: the goals start after the mission ends (duration_s 50), got 80"]
    for argv in (["validate", str(bad)], ["fly", str(bad)], ["sitl", str(bad)],
                 ["agent", "--mission", str(bad), "--robot", "1"], ["campaign", str(grid)]):
        rc, err = _run_cli(argv, capsys)
        assert rc == 2 and "Traceback" not in err, (argv, err)
        for line in expected:
            assert line in err, (argv, err)
        if argv[0] in ("fly", "sitl", "agent"):                        # one format for the three
            assert err.splitlines()[0] == f"swarmlift {argv[0]}: {bad}: invalid mission", err
            assert all(x.startswith("  ") for x in err.splitlines()[1:]), err
    assert sorted(p.name for p in files.iterdir()) == ["a_file", "bad.yaml", "grid.yaml", "long.key", "runs_dir"]


def test_a_real_process_prints_no_traceback(tmp_path):
    """The same through `python -m swarmlift.cli` (the installed entry point): exit 2, no traceback."""
    for argv in (["fly", str(tmp_path / "x.yaml")], ["sitl", HOVER, "--bind", "nohost"],
                 ["agent", "--mission", HOVER, "--robot", "1", "--connect", "udpin://h:0"]):
        r = subprocess.run([sys.executable, "-m", "swarmlift.cli", *argv], cwd=tmp_path, capture_output=True,
                           text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.strip(), (argv, r.stderr)
    assert not list(tmp_path.iterdir())


# --- run folders: complete or absent, never a partial one left behind ----------------------------
_SLOW_FLIGHT = r"""
import functools, sys, time
sys.path.insert(0, {tests!r})
import test_fly
import swarmlift.fly as F

class Slow(test_fly.FakeAgent):
    said = False
    def step(self, now):
        if now > 0.3 and not Slow.said:
            Slow.said = True
            print("flying", flush=True)
        time.sleep(0.002)
        super().step(now)

make_swarm, _, _ = test_fly.fake_parts()
F.fly = functools.partial(F.fly, make_swarm=make_swarm, make_agent=lambda m, k, t: Slow(m, k, t))
from swarmlift.cli import main
sys.exit(main(["fly", {mission!r}, "--out", "out", "--no-progress", "--duration", "20"]))
"""


def _start_slow_flight(cwd: Path) -> subprocess.Popen:
    d = yaml.safe_load(Path(HOVER).read_text())
    d["report"] = {"plots": False, "rrd": False}                      # cheap outputs: the folder is what counts
    (cwd.parent / f"{cwd.name}-m.yaml").write_text(yaml.safe_dump(d))
    code = _SLOW_FLIGHT.format(tests=str(ROOT / "tests"), mission=str(cwd.parent / f"{cwd.name}-m.yaml"))
    p = subprocess.Popen([sys.executable, "-c", code], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.stdout.readline().strip() == "flying", p.stderr.read() if p.poll() is not None else "no output"
    assert list(cwd.glob(".out.partial-*"))                        # the flight writes into its hidden folder
    return p


@pytest.mark.parametrize("sig", [signal.SIGTERM])     # Ctrl-C: test_fly; SIGHUP takes the same handler
def test_a_signalled_flight_leaves_a_complete_folder_and_no_partial(tmp_path, sig):
    p = _start_slow_flight(tmp_path)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and "Traceback" not in err, err           # interrupted: a result, not a crash
    assert [x.name for x in tmp_path.iterdir()] == ["out"]
    import json
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["interrupted"] is True and 0.3 < s["sim_time_s"] < 20


def test_a_killed_flights_partial_folder_is_swept_by_the_next_flight(tmp_path):
    p = _start_slow_flight(tmp_path)
    p.kill()                                                            # SIGKILL: nothing can clean up
    p.communicate(timeout=30)
    left = list(tmp_path.glob(".out.partial-*"))
    assert len(left) == 1 and not (tmp_path / "out").exists()
    (tmp_path / ".out.partial-notapid").mkdir()                        # not ours: kept
    import test_fly
    from swarmlift.fly import fly
    make_swarm, make_agent, _ = test_fly.fake_parts()
    s = fly(test_fly.mission_with(duration_s=2.0, controller={"transport_start_s": 1.0},
                                  report={"plots": False, "rrd": False}), tmp_path / "out",
            make_swarm=make_swarm, make_agent=make_agent)
    assert Path(s["out_dir"]) == tmp_path / "out"
    assert sorted(x.name for x in tmp_path.iterdir()) == [".out.partial-notapid", "out"]


def test_a_flight_that_cannot_start_leaves_nothing(tmp_path):
    import test_fly
    from swarmlift.fly import fly

    def broken_swarm(m, seed, gui=False):
        raise RuntimeError("no physics today")
    with pytest.raises(RuntimeError):
        fly(test_fly.mission_with(duration_s=2.0, controller={"transport_start_s": 1.0}), tmp_path / "run",
            make_swarm=broken_swarm)
    assert list(tmp_path.iterdir()) == []


def test_campaign_run_folders_of_interrupted_flights_are_removed(tmp_path, monkeypatch):
    """--save-runs: an interrupted flight leaves no folder (so the resumed campaign can fly it
    again), and a stale folder of a run without a runs.csv row is replaced, not an error."""
    import swarmlift.fly as F
    from swarmlift.campaign.grid import expand, parse_grid
    from swarmlift.campaign.runner import fly_run
    g = parse_grid(_grid(), "g.yaml")
    spec = expand(g, repeats=1, out_root=tmp_path)[0]

    def fake_fly(mission, out_dir=None, seed=None, **kw):
        out_dir.mkdir(parents=True)
        (out_dir / "summary.json").write_text("{}")
        return {"interrupted": state["interrupt"], "success": True, "tracking_error_m": {}}
    monkeypatch.setattr(F, "fly", fake_fly)
    state = {"interrupt": True}
    with pytest.raises(KeyboardInterrupt):
        fly_run(spec)
    assert not Path(spec.out_dir).exists()
    Path(spec.out_dir).mkdir(parents=True)
    (Path(spec.out_dir) / "stale.txt").write_text("from a killed try")
    state["interrupt"] = False
    assert fly_run(spec)["success"] is True
    assert [x.name for x in Path(spec.out_dir).iterdir()] == ["summary.json"]
