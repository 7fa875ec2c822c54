"""Px4Sim: a World with one real PX4 SITL instance per robot, connected and in lockstep.

    with Px4Sim(mission, seed, px4="/path/to/px4") as sim:     # or SWARMLIFT_PX4
        sim.offboard_ports[0]          # UDP port robot 1's PX4 sends its offboard link to (14540+N)
        sim.offboard_px4_ports[0]      # UDP port robot 1's PX4 listens on (14580+N)
        for _ in range(k):
            sim.step()                 # one autopilot period (4 ms): sensors -> PX4 -> motors -> physics

Start-up: listen on 4560+N, start px4 for each free instance number N (sim/px4/runtime.py),
accept each connection. `close()` (also on any exception in the constructor, and at
interpreter exit as a backstop) stops every px4 process group and closes the world; the px4
processes also get SIGKILL if this Python process dies (PR_SET_PDEATHSIG).
"""
from __future__ import annotations

import atexit
import os
import weakref
from pathlib import Path

import numpy as np

from mission.schema import Mission
from sim.px4.bridge import BootReport, Px4Bridge, Px4LinkError, SimLink
from sim.px4.hil import HilNoise, HilSensors
from sim.px4.quiescence import FLIGHT_MODES, Quiescence
from sim.px4.params import AIRFRAME_ID, AIRFRAME_NAME, airframe_file
from sim.px4.runtime import OFFBOARD_LOCAL_BASE, InstanceClaims, Px4Instance, find_px4, offboard_remote_port
from sim.world import World

HIL_SEED_CHILD = 3           # SeedSequence(seed).spawn(4)[3]: World uses 0 (wind), 1 (model autopilot, unused)
CONNECT_TIMEOUT_S = 60.0
# `swarmlift fly --autopilot px4` starts every mission time this much later (mission/timebase.py):
# after `Px4Sim.boot` (EKF2 home before t = 0) the stacks are in transport at 8.0-10.0 s
# (spool-up, MPC_TKO_RAMP_T, PX4's take-off), the model's at ~7 s; missions timed for the model
# (transport_start_s 9) start the law on PX4 at 14 s. (11 s before the boot: home took ~6 s.)
PX4_STARTUP_ALLOWANCE_S = 5.0
BOOT_SETTLE_S = 1.0          # PX4 time `Px4Sim.boot` runs on after every instance is ready
BOOT_MAX_S = 60.0            # PX4 time after which a boot that never got ready is an error
BOOT_SEED_CHILD = 4          # SeedSequence(seed).spawn(5)[4]: the boot's sensor noise, no other stream


def hil_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(HIL_SEED_CHILD + 1)[HIL_SEED_CHILD])


def boot_rng(seed: int) -> np.random.Generator:
    """The boot's own noise stream (no flight stream is drawn from while PX4 boots)."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(BOOT_SEED_CHILD + 1)[BOOT_SEED_CHILD])


class Px4Sim:
    """See the module docstring."""

    def __init__(self, mission: Mission, seed: int | None = None, *, px4: str | os.PathLike | None = None,
                 noise: HilNoise | None = None, connect_timeout_s: float = CONNECT_TIMEOUT_S,
                 keep_workdirs: bool = False, extra_params: dict[str, float] | None = None, gui: bool = False,
                 sysids: list[int] | None = None, ulog_dir: Path | None = None, quiescence: bool = False,
                 quiescence_flight: str = "full"):
        if quiescence_flight not in FLIGHT_MODES:
            raise ValueError(f"quiescence_flight must be one of {', '.join(FLIGHT_MODES)}, got {quiescence_flight!r}")
        self.quiescence_flight = quiescence_flight
        self._all_cpus = os.sched_getaffinity(0)
        self.runtime = find_px4(px4)
        self.mission = mission
        self.seed = mission.seed if seed is None else int(seed)
        self.n = mission.robot_count
        self.ulog_dir = None if ulog_dir is None else Path(ulog_dir)
        self.instances: list[Px4Instance] = []
        self._claims: InstanceClaims | None = None
        self.links: list[SimLink] = []
        self.world: World | None = None
        self.bridge: Px4Bridge | None = None
        self.quiescence: Quiescence | None = None
        self._flight_waits = True                 # False after a boot whose quiescence_flight has no waits
        self._closed = False
        atexit.register(_close_ref, weakref.ref(self))
        try:
            self.world = World(mission, seed=self.seed, gui=gui, autopilot=None)
            af = self.world.airframe
            self._claims = InstanceClaims(self.n)        # held until close(): no other flight takes these numbers
            numbers = self._claims.numbers
            ids = list(sysids) if sysids is not None else [k + 1 for k in numbers]
            self.links = [SimLink(k) for k in numbers]
            for i, k in enumerate(numbers):
                text = airframe_file(af, float(self.world.robot_mass_kg[i]),
                                     {**(extra_params or {}), "MAV_SYS_ID": int(ids[i])})
                self.instances.append(Px4Instance(self.runtime, k, AIRFRAME_ID, AIRFRAME_NAME, text,
                                                  keep_workdir=keep_workdirs))
            if quiescence:                         # pinned before rcS starts PX4's modules (threads inherit it)
                self.quiescence = Quiescence(self.pids, pin_cpu=max(os.sched_getaffinity(0)))
                self.quiescence.refresh()
            for ln, inst in zip(self.links, self.instances):
                ln.accept(connect_timeout_s, alive=inst.alive)
            nz = noise if noise is not None else HilNoise(gps_pos_m=mission.sensors.gnss_noise_m)
            sensors = HilSensors(mission.home, mission.world.gravity_m_s2, hil_rng(self.seed), nz)
            self.bridge = Px4Bridge(self.world, self.links, sensors, alive=self.all_alive)
            if self.quiescence is not None:
                self.bridge.quiesce = self.quiescence.wait
                # before the first HIL_SENSOR `simulator start` polls for it on wall time (100 us)
                self.bridge.quiesce_start = lambda: self.quiescence.wait(strict=False)
        except BaseException:
            self.close()
            raise

    @property
    def instance_numbers(self) -> list[int]:
        return [inst.n for inst in self.instances]

    @property
    def offboard_ports(self) -> list[int]:
        """Per robot: the local UDP port its PX4 sends the offboard/onboard-API link to."""
        return [offboard_remote_port(inst.n) for inst in self.instances]

    @property
    def offboard_px4_ports(self) -> list[int]:
        """Per robot: the UDP port its PX4 binds for the offboard link (14580+N)."""
        return [OFFBOARD_LOCAL_BASE + inst.n for inst in self.instances]

    @property
    def pids(self) -> list[int]:
        return [inst.pid for inst in self.instances if inst.pid is not None]

    @property
    def t_s(self) -> float:
        return self.world.t_s

    def all_alive(self) -> bool:
        return all(inst.alive() for inst in self.instances)

    def boot(self, ready=lambda: True, *, settle_s: float = BOOT_SETTLE_S, max_s: float = BOOT_MAX_S,
             missing=None) -> BootReport:
        """Boot every PX4 on its own clock with the world frozen (`Px4Bridge.boot`: sensors of the
        world's present state, the flight's noise levels drawn from `boot_rng(seed)`) until all
        answer, `ready()` holds and `settle_s` of PX4 time more have passed (`missing()`: what a
        boot that never got ready lacks, for its error). Call before the first
        `step()`; the world's time, state and RNG streams are those of a flight without a boot.
        (Noise-free boot sensors stall PX4 v1.12: it stopped answering at ~1.5 s of PX4 time.)"""
        b = self.bridge
        sensors = HilSensors(self.mission.home, self.mission.world.gravity_m_s2, boot_rng(self.seed), b.sensors.noise)
        report = b.boot(sensors, ready, settle_steps=round(settle_s / b.tick_s), max_steps=round(max_s / b.tick_s),
                        missing=missing)
        if self.quiescence is not None:
            self.quiescence.children = False          # rcS has run: PX4's own threads from here on
            if self.quiescence_flight in ("unpinned", "free"):
                self.quiescence.unpin(self._all_cpus)
            if self.quiescence_flight in ("pinned", "free"):
                self.bridge.quiesce = lambda: None
                self._flight_waits = False
        return report

    def quiesce(self) -> None:
        """With `quiescence`: until every PX4 is idle at its present time (sim/px4/quiescence.py)."""
        if self.quiescence is not None and self._flight_waits:
            self.quiescence.wait()

    def step(self, count: int = 1) -> None:
        try:
            for _ in range(int(count)):
                self.bridge.step()
        except Px4LinkError as err:
            raise Px4LinkError(f"{err}; {self._last_words()}") from None

    def _last_words(self) -> str:
        """Each instance's last answered PX4 time and last console line (what a stall looked like)."""
        out = []
        for ln, inst in zip(self.links, self.instances):
            lines = [x for x in inst.output().splitlines() if x.strip()]
            out.append(f"instance {inst.n}: last answer {ln.actuator_time_us} us, "
                       f"console {lines[-1].strip() if lines else '(empty)'!r}")
        return "; ".join(out)

    def keep_ulogs(self, dest: Path) -> list[Path]:
        """Copy every instance's ULog files into dest."""
        out = []
        for inst in self.instances:
            out += inst.keep_ulogs(Path(dest))
        return out

    def close(self) -> None:
        """Links, every PX4 process group (ULogs copied to ulog_dir first), the world. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.quiescence is not None:
            self.quiescence.close()
        try:
            for ln in self.links:
                ln.close()
        finally:
            try:
                for inst in self.instances:
                    inst.stop(remove_workdir=False)
                    try:
                        if self.ulog_dir is not None:
                            inst.keep_ulogs(self.ulog_dir)
                    finally:
                        inst.remove_workdir()
            finally:
                if self._claims is not None:
                    self._claims.release()
                if self.world is not None:
                    self.world.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _close_ref(ref) -> None:
    sim = ref()
    if sim is not None:
        sim.close()
