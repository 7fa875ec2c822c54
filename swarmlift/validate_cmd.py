"""`swarmlift validate [MISSION ...]`: check mission files, print one line per problem.

Exit 0 when every file is valid, 2 otherwise (the same code `swarmlift fly` uses for bad input).
"""
from __future__ import annotations

import sys
from pathlib import Path

from mission import MISSION_DIR
from mission.loader import MissionError, load_mission


def add_arguments(p) -> None:
    p.add_argument("missions", nargs="*", help="mission YAML files (default: every file in mission/)")


def run(args) -> int:
    paths = [Path(m) for m in args.missions] or sorted(MISSION_DIR.glob("*.yaml"))
    bad = 0
    for path in paths:
        try:
            m = load_mission(path)
        except MissionError as err:
            bad += 1
            print(f"{path}: invalid", file=sys.stderr)
            for line in str(err).splitlines():
                print(f"  {line}", file=sys.stderr)
            continue
        print(f"{path}: ok ({m.name}: {m.robot_count} robots, {m.payload.mass_kg:g} kg, "
              f"{len(m.goals)} goals, {len(m.events)} events)")
    return 2 if bad else 0
