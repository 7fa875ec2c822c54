"""The world's per-body PyBullet traffic of one physics step in two compiled calls: every body's
state read with ONE actual-state request (pybullet's Python API makes two: position + orientation,
then velocity) and every body's world-frame force and torque sent in a few multi-entry
external-force commands (the Python API sends one command per call: 2 per body per step).

Measured at 500 airborne robots (docs/PERFORMANCE.md, "Session 13 (h/s500)"): PyBullet's own
cost per command (~1-2 us, the physics server's command processing in DIRECT mode), not Python,
is most of the reads' and forces' time, so the lever is fewer commands, not faster calls.

How: the physics client's C handle is pybullet's `sPhysicsClients1[client]` (a static array of
the extension module, found in its ELF symbol table; its exported C API, `b3*`, is called
through ctypes function pointers from numba kernels). The C API's multi-entry force command
writes entry k's force and position at [k + i] where the server reads [3 k + i]
(PhysicsClientC_API.cpp `b3ApplyExternalForce`, bullet3 3.25): the kernel lets the API fill each
entry's body, link and flags and then writes the doubles at the server's offsets, which
`attach` finds by sending a sentinel entry once. Entries, their order and each body's force
then torque are those of the per-call path: the flights are bit-identical (tests/test_world.py).

What it relies on, each checked by `attach` before use (`attach_or_reason` says which failed):
1. pybullet's extension module is an ELF64 little-endian shared object whose .symtab still
   lists the static `sPhysicsClients1` (a stripped build has no .symtab: no symbol, no path)
   and `b3CanSubmitCommand` (to place the table at run time);
2. the client is a connected DIRECT client and its table entry a handle that accepts commands;
3. the exported `b3*` functions of `_FN_NAMES` with the signatures declared below (bullet3's
   PhysicsClientC_API.h, 3.25; not checkable as such: checks 4 and 5 exercise them);
4. the multi-entry force command's doubles where a sentinel entry shows them, one capacity of
   entries (MAX_SDF_BODIES) between the force and position arrays;
5. a compiled read of every body equal to pybullet's getBasePositionAndOrientation +
   getBaseVelocity.
Anything else (another pybullet build, a GUI client): `attach` returns None with a
RuntimeWarning naming the check, and the World keeps pybullet's Python calls (same flight bit
for bit, tests/test_world.py)."""
from __future__ import annotations

import ctypes
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic

from sim.world_kernels import forces_kernel

_U64, _I32 = ctypes.c_uint64, ctypes.c_int
_SCAN_BYTES = 32768                # the force command's arguments lie within (30.7 kB at 512 entries)


@intrinsic
def _load_u64(typingctx, addr):
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.PointerType(ir.IntType(64))))
    return types.uint64(types.uint64), codegen


@intrinsic
def _load_f64(typingctx, addr):
    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.PointerType(ir.DoubleType())))
    return types.float64(types.uint64), codegen


@intrinsic
def _store_f64(typingctx, addr, val):
    def codegen(context, builder, signature, args):
        builder.store(args[1], builder.inttoptr(args[0], ir.PointerType(ir.DoubleType())))
        return context.get_dummy_value()
    return types.void(types.uint64, types.float64), codegen


def _c_call(ret, *argtys):
    """An intrinsic calling the C function at address `addr` (uint64) with argument types argtys
    (numba types; ret: its return type, types.void for none): call(addr, *args). Addresses are
    runtime values, so the kernels calling them are cached (ctypes function objects passed to a
    kernel cost ~0.2 ms of dispatch per call)."""
    sig = ret(types.uint64, *argtys)

    def codegen(context, builder, signature, args):
        lret = ir.VoidType() if ret is types.void else context.get_value_type(ret)
        fnty = ir.FunctionType(lret, [context.get_value_type(t) for t in argtys])
        out = builder.call(builder.inttoptr(args[0], fnty.as_pointer()), args[1:])
        return context.get_dummy_value() if ret is types.void else out
    arity = len(argtys)
    if arity == 1:
        def typer(typingctx, addr, a):
            return sig, codegen
    elif arity == 2:
        def typer(typingctx, addr, a, b):
            return sig, codegen
    elif arity == 5:
        def typer(typingctx, addr, a, b, c, d, e):
            return sig, codegen
    elif arity == 6:
        def typer(typingctx, addr, a, b, c, d, e, f):
            return sig, codegen
    elif arity == 8:
        def typer(typingctx, addr, a, b, c, d, e, f, g, h):
            return sig, codegen
    else:
        raise ValueError(arity)
    return intrinsic(typer)


_u64, _i32 = types.uint64, types.int32
_init_read = _c_call(_u64, _u64, _i32)            # b3RequestActualStateCommandInit(client, body)
_submit = _c_call(_u64, _u64, _u64)               # b3SubmitClientCommandAndWaitStatus(client, command)
_status_type = _c_call(_i32, _u64)                # b3GetStatusType(status)
_get_state = _c_call(_i32, *([_u64] * 8))         # b3GetStatusActualState(status, 7 out pointers)
_init_force = _c_call(_u64, _u64)                 # b3ApplyExternalForceCommandInit(client)
_add_force = _c_call(types.void, _u64, _i32, _i32, _u64, _u64, _i32)   # (command, body, link, force*, pos*, flag)
_add_torque = _c_call(types.void, _u64, _i32, _i32, _u64, _i32)       # (command, body, link, torque*, flag)
_init_step = _c_call(_u64, _u64)                  # b3InitStepSimulationCommand(client)


@njit(cache=True)
def read_kernel(fns, h, ids, S, slots, done):
    """S[b] = (position, quaternion xyzw, linear velocity, angular velocity) of body ids[b]: one
    actual-state request each. fns: the C API's addresses (BulletDirect.fns); `slots`: the address
    of two writable uint64 (the C API's out pointers). Returns the first row whose request did not
    complete (-1: all did)."""
    for b in range(ids.shape[0]):
        st = _submit(fns[1], h, _init_read(fns[0], h, ids[b]))
        if _status_type(fns[2], st) != done:
            return b
        _get_state(fns[3], st, 0, 0, 0, 0, slots, slots + np.uint64(8), 0)     # uint64 + int would be float64
        q, qd = _load_u64(slots), _load_u64(slots + np.uint64(8))
        if q == 0 or qd == 0:
            return b
        for j in range(7):
            S[b, j] = _load_f64(q + np.uint64(8 * j))
        for j in range(6):
            S[b, 7 + j] = _load_f64(qd + np.uint64(8 * j))
    return -1


@njit(cache=True)
def apply_kernel(fns, h, ids, ft, S, off_f, off_p, per_command, zeros3, flag):
    """Body ids[b] gets world-frame force ft[b, 0] at its base position S[b, 0:3] and torque
    ft[b, 1], in order b = 0, 1, ... (force then torque), per_command bodies per command."""
    n = ids.shape[0]
    start = 0
    while start < n:
        stop = min(n, start + per_command)
        cmd = _init_force(fns[4], h)
        for b in range(start, stop):                   # body, link and flags of each entry
            _add_force(fns[5], cmd, ids[b], -1, zeros3, zeros3, flag)
            _add_torque(fns[6], cmd, ids[b], -1, zeros3, flag)
        k = 0
        for b in range(start, stop):                   # the doubles where the server reads them
            for j in range(3):
                at = np.uint64(8 * (3 * k + j))
                nx = np.uint64(8 * (3 * k + 3 + j))
                _store_f64(cmd + off_f + at, ft[b, 0, j])
                _store_f64(cmd + off_p + at, S[b, j])
                _store_f64(cmd + off_f + nx, ft[b, 1, j])
                _store_f64(cmd + off_p + nx, 0.0)
            k += 2
        _submit(fns[1], h, cmd)
        start = stop


@njit(cache=True)
def run_kernel(fns, h, ids, slots, done, off_f, off_p, per_command, zeros3, flag,
               S0, out, R, wv, alpha, W, rp, drag_b, hook_r, anchor_local, cab, breaking_n, snap, ft):
    """out.shape[0] physics steps in one call, each what World's per-step path does: the world's
    forces (sim.world_kernels.forces_kernel on the current state), the force command
    (apply_kernel), one simulation step (b3InitStepSimulationCommand, submitted as
    pybullet.stepSimulation submits it) and every body's state read into out[s] (read_kernel);
    the current state is S0, then out[s - 1]. Returns 2 * (steps done) + 1 when a cable snapped at
    the next step (its forces computed on the current state, `snap` marks the cables, nothing
    applied: the caller releases them and completes that step), 2 * (steps done) when all ran,
    -1 - row when body row's state request failed (that step's simulation step done)."""
    for s in range(out.shape[0]):
        S = S0 if s == 0 else out[s - 1]
        if forces_kernel(S, R, wv, alpha, W, rp, drag_b, hook_r, anchor_local, cab, breaking_n, snap, ft):
            return 2 * s + 1
        apply_kernel(fns, h, ids, ft, S, off_f, off_p, per_command, zeros3, flag)
        _submit(fns[1], h, _init_step(fns[7], h))
        bad = read_kernel(fns, h, ids, out[s], slots, done)
        if bad >= 0:
            return -1 - bad
    return 2 * out.shape[0]


_FN_NAMES = ("b3RequestActualStateCommandInit", "b3SubmitClientCommandAndWaitStatus", "b3GetStatusType",
             "b3GetStatusActualState", "b3ApplyExternalForceCommandInit", "b3ApplyExternalForce",
             "b3ApplyExternalTorque", "b3InitStepSimulationCommand")


def _elf_symbols(path: str, names: tuple[str, ...]) -> dict[str, int]:
    """st_value of each of `names` found in the ELF64 little-endian file's .symtab (only the
    headers, the symbol table and its string table are read: the file is 140 MB)."""
    out: dict[str, int] = {}
    sym_t = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("shndx", "<u2"), ("value", "<u8"),
                      ("size", "<u8")])
    with open(path, "rb") as fh:
        head = fh.read(64)
        if head[:4] != b"\x7fELF" or head[4] != 2 or head[5] != 1:
            return out
        shoff, = struct.unpack_from("<Q", head, 0x28)
        shentsize, shnum = struct.unpack_from("<HH", head, 0x3A)
        fh.seek(shoff)
        raw = fh.read(shentsize * shnum)
        secs = [struct.unpack_from("<IIQQQQIIQQ", raw, i * shentsize) for i in range(shnum)]
        for sh in secs:
            if sh[1] != 2 or sh[9] != sym_t.itemsize:      # SHT_SYMTAB
                continue
            st = secs[sh[6]]
            fh.seek(st[4])
            strtab = fh.read(st[5])
            fh.seek(sh[4])
            syms = np.frombuffer(fh.read(sh[5]), sym_t)
            for name in names:
                at = strtab.find(b"\0" + name.encode() + b"\0")
                if at >= 0:
                    hit = np.flatnonzero(syms["name"] == at + 1)
                    if len(hit):
                        out[name] = int(syms["value"][hit[0]])
    return out


@dataclass(frozen=True)
class _Api:
    lib: ctypes.CDLL
    handles: int                   # address of sPhysicsClients1


_API: list = []                    # [] not tried yet, [_Api] or [why it is unavailable]


def _api() -> _Api | str:
    if not _API:
        _API.append(_load_api())
    return _API[0]


def _fn(lib, name, res, *args):
    f = getattr(lib, name)
    f.restype, f.argtypes = res, list(args)
    return f


def _load_api() -> _Api | str:
    """The extension's C API and client table, or why not."""
    try:
        lib = ctypes.CDLL(p.__file__)
        found = _elf_symbols(p.__file__, ("sPhysicsClients1", "b3CanSubmitCommand"))
        if len(found) != 2:
            return f"{sorted({'sPhysicsClients1', 'b3CanSubmitCommand'} - set(found))} not in {p.__file__}'s symbol table"
        table, anchor = found["sPhysicsClients1"], found["b3CanSubmitCommand"]
        base = ctypes.cast(lib.b3CanSubmitCommand, ctypes.c_void_p).value - anchor
        return _Api(lib, base + table)
    except (OSError, AttributeError, ValueError, struct.error) as e:
        return f"pybullet's C API not loadable ({type(e).__name__}: {e})"


class BulletDirect:
    """One client's compiled reads and force commands (build with `attach`)."""

    def __init__(self, api: _Api, handle: int, body_ids, done: int, off_f: int, off_p: int, capacity: int):
        self.fns = np.array([ctypes.cast(getattr(api.lib, name), ctypes.c_void_p).value for name in _FN_NAMES],
                            dtype=np.uint64)
        self.handle = np.uint64(handle)
        self.ids = np.asarray(body_ids, dtype=np.int32)
        self._done = np.int32(done)
        self._off_f, self._off_p = np.uint64(off_f), np.uint64(off_p)
        self._per_command = capacity // 2                       # a force and a torque entry per body
        self._slots_buf = np.zeros(2, dtype=np.uint64)
        self._slots = np.uint64(self._slots_buf.ctypes.data)
        self._zeros3_buf = np.zeros(3)
        self._zeros3 = np.uint64(self._zeros3_buf.ctypes.data)
        self._flag = np.int32(p.WORLD_FRAME)

    def read(self, S: np.ndarray) -> None:
        """S (M, 13) <- every body's state, as getBasePositionAndOrientation + getBaseVelocity."""
        bad = read_kernel(self.fns, self.handle, self.ids, S, self._slots, self._done)
        if bad >= 0:
            raise RuntimeError(f"pybullet: the state request of body {int(self.ids[bad])} failed")

    def run_args(self) -> tuple:
        """run_kernel's first arguments (this client's handle, addresses and constants)."""
        return (self.fns, self.handle, self.ids, self._slots, self._done, self._off_f, self._off_p,
                self._per_command, self._zeros3, self._flag)

    def apply(self, ft: np.ndarray, S: np.ndarray) -> None:
        """Body b: world-frame force ft[b, 0] at S[b, 0:3], then torque ft[b, 1] (as
        applyExternalForce(..., WORLD_FRAME) + applyExternalTorque(..., WORLD_FRAME))."""
        apply_kernel(self.fns, self.handle, self.ids, ft, S, self._off_f, self._off_p, self._per_command,
                     self._zeros3, self._flag)


def attach(client: int, body_ids, probe_body: int) -> BulletDirect | None:
    """The compiled path for these bodies of a DIRECT client, or None with a RuntimeWarning that
    names the check that failed (see the module docstring): the caller then uses pybullet's
    Python calls. `probe_body`: a static body (the ground) that receives the zero sentinel force."""
    got = attach_or_reason(client, body_ids, probe_body)
    if isinstance(got, str):
        warnings.warn(f"sim/bullet_direct.py not used, pybullet's per-body Python calls instead "
                      f"(same flight, slower): {got}", RuntimeWarning, stacklevel=2)
        return None
    return got


def attach_or_reason(client: int, body_ids, probe_body: int) -> BulletDirect | str:
    """`attach`'s work: the compiled path, or why it cannot be used (one line)."""
    api = _api()
    if isinstance(api, str):
        return api
    lib = api.lib
    try:
        info = p.getConnectionInfo(physicsClientId=client)
        if not info.get("isConnected") or info.get("connectionMethod") != p.DIRECT:
            return f"client {client} is not a connected DIRECT client ({info})"
        handle = _U64.from_address(api.handles + 8 * int(client)).value
        if not handle or _fn(lib, "b3CanSubmitCommand", _I32, _U64)(handle) != 1:
            return f"client {client}'s C handle does not accept commands"
        ids = [int(b) for b in body_ids]
        init_read = _fn(lib, "b3RequestActualStateCommandInit", _U64, _U64, _I32)
        submit = _fn(lib, "b3SubmitClientCommandAndWaitStatus", _U64, _U64, _U64)
        done = _fn(lib, "b3GetStatusType", _I32, _U64)(submit(handle, init_read(handle, ids[0])))
        # the force command's double arrays: a sentinel entry 0 (written where the server reads it)
        init_force = _fn(lib, "b3ApplyExternalForceCommandInit", _U64, _U64)
        add_force = _fn(lib, "b3ApplyExternalForce", None, _U64, _I32, _I32, _U64, _U64, _I32)
        sentinel = np.array([1.0 + 2.0 ** -40, -3.0 - 2.0 ** -38, 5.0 + 2.0 ** -37,
                             -7.0 - 2.0 ** -36, 11.0 + 2.0 ** -35, -13.0 - 2.0 ** -34])
        cmd = init_force(handle)
        add_force(cmd, int(probe_body), -1, sentinel[:3].ctypes.data, sentinel[3:].ctypes.data, p.WORLD_FRAME)
        raw = ctypes.string_at(cmd, _SCAN_BYTES)
        off_f, off_p = raw.find(sentinel[:3].tobytes()), raw.find(sentinel[3:].tobytes())
        for off in (off_f, off_p):
            if off >= 0:
                ctypes.memset(cmd + off, 0, 24)
        submit(handle, cmd)                             # a zero force on the static body
        if off_f < 0 or off_p <= off_f or (off_p - off_f) % 24 or raw.count(sentinel[:3].tobytes()) != 1:
            return f"the force command's layout differs (force at {off_f}, position at {off_p})"
        capacity = (off_p - off_f) // 24               # MAX_SDF_BODIES entries
        if capacity < 2 or off_p + 24 * capacity > _SCAN_BYTES:
            return f"the force command's capacity {capacity} does not fit"
        bd = BulletDirect(api, handle, ids, done, off_f, off_p, capacity)
        S = np.empty((len(ids), 13))
        bd.read(S)
        ref = np.array([[v for part in p.getBasePositionAndOrientation(i, client) + p.getBaseVelocity(i, client)
                         for v in part] for i in ids])
        if not np.array_equal(S, ref):
            return "a compiled read differs from getBasePositionAndOrientation + getBaseVelocity"
        return bd
    except (OSError, AttributeError, ValueError, RuntimeError, ctypes.ArgumentError) as e:
        return f"{type(e).__name__}: {e}"
