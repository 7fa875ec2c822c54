"""`swarmlift` command line. Each subcommand lives in its own module and registers its
arguments through `add_arguments(parser)` and runs through `run(args) -> int`."""
from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help)
COMMANDS = {
    "fly": ("swarmlift.fly_cmd", "fly a mission in lockstep and write a flight report"),
    "sitl": ("swarmlift.sitl", "run a mission's world in real time behind UDP MAVLink endpoints"),
    "agent": ("swarmlift.agent_cmd", "run one robot's flight stack against an autopilot link"),
    "inspect": ("swarmlift.report.inspect", "open a run's telemetry.rrd in the rerun viewer"),
    "campaign": ("swarmlift.campaign.cli", "run a benchmark campaign (the paper's Fig. 5 grid by default)"),
    "validate": ("swarmlift.validate_cmd", "check mission files and print problems"),
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmlift",
        description="Cooperative cable transport by quadrotor swarms: fly missions, run SITL, run agents, benchmark.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (mod, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        p.set_defaults(_module=mod)
        try:
            importlib.import_module(mod).add_arguments(p)
        except ModuleNotFoundError as err:
            if err.name != mod:
                raise
            p.set_defaults(_missing=True)
    args = parser.parse_args(argv)
    if getattr(args, "_missing", False):
        print(f"swarmlift {args.command}: not available in this build", file=sys.stderr)
        return 2
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
