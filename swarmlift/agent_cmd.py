"""`swarmlift agent --mission M --robot I --connect URL [--sensors udpin://127.0.0.1:15540+i]`

Runs one robot's flight stack in real time: the Agent against the autopilot link at `--connect`
(PX4 SITL / `swarmlift sitl`: udpin://127.0.0.1:14540+i by default; MAVSDK: mavsdk+udpin://...), fed with the
SensorFrame JSON datagrams arriving at `--sensors` (default udpin://127.0.0.1:15540+i, the
`swarmlift sitl` sensor port), stepped at the mission's control rate. Ctrl-C / SIGTERM stop it
(the autopilot's offboard-loss failsafe then holds the vehicle). Exit 0 when the agent reports
done, 2 on bad arguments or mission, 3 if the link cannot be opened.
"""
from __future__ import annotations

import signal
import socket
import sys
import time
from urllib.parse import urlsplit


def add_arguments(p) -> None:
    p.add_argument("--mission", required=True, help="mission YAML file")
    p.add_argument("--robot", type=int, required=True, help="robot number k (1-based, = MAVLink system id)")
    p.add_argument("--connect", default=None, help="autopilot link URL (default udpin://127.0.0.1:14540+k-1)")
    p.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits or 32 raw bytes); default: the "
                        "SWARMLIFT_SIGNING_KEY environment variable, else unsigned")
    p.add_argument("--sensors", default=None, help="sensor frames URL (default udpin://127.0.0.1:15540+k-1)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    p.add_argument("--status-every", type=float, default=2.0, help="seconds between status lines (0: off)")


def _sensor_address(url: str) -> tuple[str, int]:
    """--sensors udpin://host:port -> the address to bind (checked like a link URL)."""
    from protocol.link_url import parse_link_url
    try:
        u = parse_link_url(url)
    except ValueError as err:
        raise ValueError(f"--sensors: {err}") from None
    if u.mavsdk or u.scheme not in ("udpin", "udp"):
        raise ValueError(f"--sensors must be udpin://host:port, got {url!r}")
    return u.host or "0.0.0.0", int(u.port)


def _sensor_socket(url: str):
    host, port = _sensor_address(url)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, port))
    s.setblocking(False)
    return s


def _drain(sock, agent, stats) -> None:
    from protocol.messages import SensorFrame
    while True:
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        try:
            agent.on_sensors(SensorFrame.from_json(data))
            stats["frames"] += 1
        except ValueError:
            stats["bad_frames"] += 1


def run(args) -> int:
    from mission.loader import MissionError, load_mission
    try:
        mission = load_mission(args.mission)
    except MissionError as err:
        from swarmlift.options import mission_refusal
        print(mission_refusal("agent", args.mission, err), file=sys.stderr)
        return 2
    k = int(args.robot)
    if not 1 <= k <= mission.robot_count:
        print(f"swarmlift agent: --robot must be 1..{mission.robot_count}, got {k}", file=sys.stderr)
        return 2
    connect = args.connect or f"udpin://127.0.0.1:{14540 + k - 1}"
    sensors = args.sensors or f"udpin://127.0.0.1:{15540 + k - 1}"
    from protocol.link_url import parse_link_url
    from swarmlift import options
    try:
        try:
            u = parse_link_url(connect)
        except ValueError as err:
            raise options.OptionError(f"--connect: {err}") from None
        if u.mavsdk and mission.controller.ekf_origin != "off":
            raise options.OptionError(f"--connect {connect}: the MAVSDK link cannot read the EKF origin that "
                                      f"controller.ekf_origin {mission.controller.ekf_origin} needs (use a udpin:// "
                                      "or serial:// URL, or ekf_origin off)")
        _sensor_address(sensors)
        options.number(args.duration, "--duration", gt=0)
        options.number(args.status_every, "--status-every", ge=0)
    except ValueError as err:
        print(f"swarmlift agent: {err}", file=sys.stderr)
        return 2
    from flightstack.agent import Agent
    from flightstack.link import open_link
    from protocol.signing import exposure_warning, load_key
    try:
        key = load_key(args.signing_key_file)
    except (OSError, ValueError) as err:
        print(f"swarmlift agent: {err}", file=sys.stderr)
        return 2
    if connect.startswith(("udp://", "udpin://")):
        warning = exposure_warning(urlsplit(connect).hostname or "0.0.0.0", key is not None, "autopilot link")
        if warning:
            print(warning, file=sys.stderr, flush=True)
    try:
        link = open_link(connect, k, **({"signing_key": key} if key is not None else {}))
        sock = _sensor_socket(sensors)
    except (OSError, ValueError) as err:
        print(f"swarmlift agent: cannot open {connect} / {sensors}: {err}", file=sys.stderr)
        return 3
    agent = Agent(mission, k, link)
    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True
    old = [signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)]
    period = 1.0 / mission.controller.control_rate_hz
    stats = {"frames": 0, "bad_frames": 0}
    t0 = time.monotonic()
    next_t, last_print = t0, t0
    try:
        while not stop["flag"]:
            now = time.monotonic()
            if args.duration is not None and now - t0 >= args.duration:
                break
            _drain(sock, agent, stats)
            agent.step(now)
            st = agent.status
            if args.status_every and now - last_print >= args.status_every:
                last_print = now
                print(f"robot {k} t={st.t_mission_s:7.2f} {st.phase.value:14s} mode={st.mode:8s} "
                      f"goal={st.goal:8s} T={st.tension_n:5.1f} N frames={stats['frames']}", flush=True)
            if st.done:
                return 0
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > 1.0:        # fell far behind: do not try to catch up
                next_t = time.monotonic()
        return 0 if agent.status.done else 1
    finally:
        for s, h in zip((signal.SIGINT, signal.SIGTERM), old):
            signal.signal(s, h)
        sock.close()
        agent.close()
