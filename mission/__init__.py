"""Mission files: the YAML schema (`mission.schema`), its loader and the ready-to-fly missions
shipped beside this file (frame conventions: `protocol.frames`).

Both `sim/` and `flightstack/` read missions; the mission file and GNSS time are the only
things the robots share (no inter-robot communication).
"""
from pathlib import Path

MISSION_DIR = Path(__file__).resolve().parent
DEFAULT_MISSION = MISSION_DIR / "five_robots_terrace.yaml"
