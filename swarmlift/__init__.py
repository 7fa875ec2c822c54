"""swarmlift: the application around `sim` and `flightstack` - the command line (`swarmlift.cli`),
lockstep mission flights (`swarmlift.fly`), real-time SITL (`swarmlift.sitl`), per-robot agent
processes (`swarmlift.agent_cmd`), flight reports (`swarmlift.report`) and benchmark campaigns
(`swarmlift.campaign`)."""
__version__ = "0.1.0"
