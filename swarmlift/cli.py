"""`swarmlift` command line. Each subcommand lives in its own module and registers its
arguments through `add_arguments(parser)` and runs through `run(args) -> int`; the modules load
the simulator and the flight stack only when they run."""
from __future__ import annotations

import argparse
import sys

from swarmlift import agent_cmd, fly_cmd, sitl, validate_cmd
from swarmlift.campaign import cli as campaign_cli
from swarmlift.report import inspect as inspect_cmd

# subcommand -> (module, one-line help)
COMMANDS = {
    "fly": (fly_cmd, "fly a mission in lockstep and write a flight report"),
    "sitl": (sitl, "run a mission's world in real time behind UDP MAVLink endpoints"),
    "agent": (agent_cmd, "run one robot's flight stack against an autopilot link"),
    "inspect": (inspect_cmd, "open a run's telemetry.rrd in the rerun viewer"),
    "campaign": (campaign_cli, "run a benchmark campaign (the paper's Fig. 5 grid by default)"),
    "validate": (validate_cmd, "check mission files and print problems"),
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmlift",
        description="Cooperative cable transport by quadrotor swarms: fly missions, run SITL, run agents, benchmark.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    args = parser.parse_args(argv)
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
