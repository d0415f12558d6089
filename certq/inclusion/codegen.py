"""Interval tapes compiled to C: the rules of certq/native/interval.c in one loop nest per
axis set.

:class:`CompiledTape` runs a :class:`~certq.inclusion.tape.Tape` on broadcasting boxes the way
the numpy evaluator (:mod:`certq.inclusion.evaluate`) does, node for node with the same
outward-rounded rules, but compiled: each node depends on a set of grid axes (those of the
inputs in its cone), and the nodes of one axis set are computed together in one C loop nest
over those axes, in registers. A node read by a larger axis set is stored in an array over its
own axes, exactly as numpy broadcasting would store it, so a vehicle's Jacobian that depends on
its heading and inputs only is still computed over headings x inputs, not over every cell.
Nodes that depend on no input are folded once by the numpy rules (the caller passes their
values) and written into the source as exact hexadecimal constants.

Kernels are generated per tape and per pattern of input axes, compiled by
:mod:`certq.native` (cached on disk) and kept by the CompiledTape. The C rule of each node is
named by the operation registry (:mod:`certq.inclusion.ops`).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import casadi as ca
import numpy as np

from certq import native
from certq.inclusion.interval import BIG_ANGLE, HALF_PI_HI, LIBM_ULPS, MAX, PI_HI, SLACK
from certq.inclusion.ops import OPERATIONS
from certq.inclusion.tape import Tape
from certq.inclusion.values import NO, Value, output_value

MIN_POINTS = 1 << 12  # below this many boxes, numpy's per-call overhead is small anyway
_HISTORY = 4  # recent calls whose stored arrays a kernel keeps for reuse
_ZERO_OPERAND = ("0.0", "0.0", "0", "0")  # the C operand of a constant 0 without flags


def available() -> bool:
    """Whether tapes can be compiled here (a C compiler, and CERTQ_NATIVE is not 0)."""
    return native.enabled()


class CompiledTape:
    """The compiled kernels of one tape, one per pattern of input axes, built on first use.

    ``constants`` holds the values of the tape's constant live nodes, as the numpy evaluator
    folds them.
    """

    def __init__(self, tape: Tape, constants: dict[int, Value]) -> None:
        self.tape, self.constants = tape, constants
        self._kernels: dict[tuple, _Kernel] = {}

    def __call__(self, args: list[tuple[np.ndarray, np.ndarray]],
                 required: bool = False) -> list[Value] | None:
        """The output values (lo, hi, jump, undefined) on the boxes ``args``, or None when the
        call is small or no compiler is available (unless ``required``)."""
        shapes = [np.broadcast_shapes(np.shape(lo), np.shape(hi)) for lo, hi in args]
        shape = np.broadcast_shapes(*shapes) if shapes else ()
        if not required and (int(np.prod(shape)) < MIN_POINTS or not available()):
            return None
        ndim = len(shape)
        padded = [(1,) * (ndim - len(s)) + tuple(s) for s in shapes]
        input_masks = [_mask(p, shape) for p in padded]
        key = (ndim, tuple(input_masks))
        kernel = self._kernels.get(key)
        if kernel is None:
            kernel = self._kernels[key] = _Kernel(self.tape, self.constants, input_masks, ndim)
        return kernel(args, padded, shape)


def _mask(s: tuple[int, ...], shape: tuple[int, ...]) -> int:
    return sum(1 << a for a, (k, n) in enumerate(zip(s, shape)) if k != 1 and n != 1)


def _sub_shape(mask: int, shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(n if mask >> a & 1 else 1 for a, n in enumerate(shape))


class _Kernel:
    """One compiled kernel: the C source of a tape for one pattern of input axes."""

    def __init__(self, tape: Tape, constants: dict[int, Value], input_masks: list[int],
                 ndim: int) -> None:
        self._history: list[tuple[list, dict]] = []  # recent calls, the latest first
        self.tape, self.constants, self.ndim = tape, constants, ndim
        self.input_masks = input_masks
        self.masks = tape.masks(input_masks)
        self._static_flags()
        self._plan()
        source = _header() + self._source()
        lib = native.load(source, "tape")
        if lib is None:
            raise RuntimeError("certq: no C compiler is available for compiled interval tapes "
                               "(set CC, or use backend='numpy')")
        self.function = lib.tape
        self.function.argtypes = [ctypes.c_void_p] * 6
        self.function.restype = None

    def _static_flags(self) -> None:
        """Whether each node's jump and undefined flags can be set at all: by its operation
        (one that may jump, is partial, is NaN at infinity or marks a jump where it drops a
        NaN operand) or by an operand's."""
        tape = self.tape
        may_j, may_u = [], []
        for k, node in enumerate(tape.nodes):
            if k in self.constants:
                _, _, j, u = self.constants[k]
                may_j.append(bool(np.any(j)))
                may_u.append(bool(np.any(u)))
            else:
                op = OPERATIONS[node.op]
                nan_in = any(may_u[a] for a in node.args)
                may_j.append(op.jumps or (op.drops_nan and nan_in) or
                             any(may_j[a] for a in node.args))
                may_u.append(op.partial or op.nan_at_inf or nan_in)
        self.may_j, self.may_u = may_j, may_u

    def _plan(self) -> None:
        """Stages and the nodes that need arrays. A stage holds the nodes with the same axes
        and the same inputs in their cones, in tape order; stages with fewer axes, then fewer
        inputs, come first, so every operand is computed before it is read."""
        tape, masks = self.tape, self.masks
        computed = [k for k, node in enumerate(tape.nodes)
                    if tape.live[k] and k not in self.constants and node.op != ca.OP_INPUT]
        cones = tape.masks([1 << i for i in range(tape.n_inputs)])  # the inputs of each node
        keys = sorted({(masks[k], cones[k]) for k in computed},
                      key=lambda mc: (bin(mc[0]).count("1"), mc[0], bin(mc[1]).count("1"), mc[1]))
        index = {key: si for si, key in enumerate(keys)}
        self.stage_of = {k: index[(masks[k], cones[k])] for k in computed}
        self.stages = [m for m, _ in keys]  # the axes of each stage
        self.stage_cones = [c for _, c in keys]
        # Only a call with every input the same could reuse a stage that reads them all: its
        # arrays (often the full-size outputs) are not kept for later calls.
        self.cone = (1 << tape.n_inputs) - 1
        stored = set(tape.outputs) - set(self.constants)
        for k in computed:
            for a in tape.nodes[k].args:
                if a in self.stage_of and self.stage_of[a] != self.stage_of[k]:
                    stored.add(a)
        # Buffers: one per scalar input, then one per stored computed node.
        self.buffer = {}
        for k, node in enumerate(tape.nodes):
            if node.op == ca.OP_INPUT and tape.live[k]:
                self.buffer[k] = node.input
        self.stored = [k for k in computed if k in stored]
        for b, k in enumerate(self.stored):
            self.buffer[k] = tape.n_inputs + b
        self.computed = computed

    # ------------------------------------------------------------------ source
    def _index(self, mask: int) -> str:
        terms = [f"i{a}*s{mask}_{a}" for a in range(self.ndim) if mask >> a & 1]
        return " + ".join(terms) or "0"

    def _operand(self, a: int, stage: int) -> tuple[str, str, str, str]:
        """C expressions (lo, hi, jump, undefined) of node a read in stage number ``stage``."""
        node = self.tape.nodes[a]
        if a in self.constants:
            return f"c{a}l", f"c{a}h", f"c{a}j", f"c{a}u"
        if self.stage_of.get(a) == stage:
            return f"l{a}", f"h{a}", f"j{a}", f"u{a}"
        b, idx = self.buffer[a], self._index(self.masks[a])
        j = f"J[{b}][{idx}]" if node.op != ca.OP_INPUT and self.may_j[a] else "0"
        u = f"U[{b}][{idx}]" if node.op != ca.OP_INPUT and self.may_u[a] else "0"
        return f"L[{b}][{idx}]", f"H[{b}][{idx}]", j, u

    def _node(self, k: int, stage: int) -> list[str]:
        node = self.tape.nodes[k]
        op = OPERATIONS[node.op]
        ops = [self._operand(a, stage) for a in node.args]
        out = [f"double l{k}, h{k}; flag j{k}, u{k};"]
        if op.selection:
            c, x = ops[0], ops[1]
            y = ops[2] if len(ops) > 2 else _ZERO_OPERAND
            out.append(f"{op.c_rule}({c[0]}, {c[1]}, {c[2]}, {c[3]}, {x[0]}, {x[1]}, {x[2]}, "
                       f"{x[3]}, {y[0]}, {y[1]}, {y[2]}, {y[3]}, &l{k}, &h{k}, &j{k}, &u{k});")
            return out
        out.append(f"j{k} = {' | '.join(o[2] for o in ops)}; "
                   f"u{k} = {' | '.join(o[3] for o in ops)};")
        a = ops[0]
        b = ops[1] if len(ops) > 1 else _ZERO_OPERAND
        if op.c_rule == "r_pow":  # integer exponents by cases, as the numpy rule takes them
            e = node.args[1]
            n = _integer_exponent(self.constants.get(e))
            powi = f"{a[3]}, {b[3]}, &l{k}, &h{k}, &j{k}, &u{k});"
            if n is not None:
                out.append(f"r_powi({a[0]}, {a[1]}, {n}, {powi}")
                return out
            if self.masks[e] == 0 and e not in self.constants:  # a scalar: numpy checks it
                out.append(f"if ({b[0]} == {b[1]} && {b[0]} == floor({b[0]}) && "
                           f"fabs({b[0]}) <= 64) r_powi({a[0]}, {a[1]}, (int){b[0]}, {powi} "
                           f"else")
        out.append(f"{op.c_rule}({a[0]}, {a[1]}, {b[0]}, {b[1]}, {a[3]}, {b[3]}, &l{k}, &h{k}, "
                   f"&j{k}, &u{k});")
        return out

    def _store(self, k: int) -> list[str]:
        b, idx = self.buffer[k], self._index(self.masks[k])
        out = [f"L[{b}][{idx}] = l{k}; H[{b}][{idx}] = h{k};"]
        if self.may_j[k]:
            out.append(f"J[{b}][{idx}] = j{k};")
        if self.may_u[k]:
            out.append(f"U[{b}][{idx}] = u{k};")
        return out

    def _source(self) -> str:
        nd = self.ndim
        lines = ["void tape(const int64_t *size, double *const *L, double *const *H, "
                 "flag *const *J, flag *const *U, const flag *skip) {",
                 "(void)size; (void)L; (void)H; (void)J; (void)U;"]
        for k, (lo, hi, j, u) in self.constants.items():
            lines.append(f"const double c{k}l = {_literal(lo)}, c{k}h = {_literal(hi)}; "
                         f"const flag c{k}j = {int(np.any(j))}, c{k}u = {int(np.any(u))};")
            lines.append(f"(void)c{k}l; (void)c{k}h; (void)c{k}j; (void)c{k}u;")
        used = set(self.masks[k] for k in self.buffer) | set(self.stages)
        for m in sorted(used):
            for a in range(nd):
                if m >> a & 1:
                    later = [f"size[{b}]" for b in range(a + 1, nd) if m >> b & 1]
                    lines.append(f"const int64_t s{m}_{a} = {' * '.join(later) or '1'}; "
                                 f"(void)s{m}_{a};")
        stored = set(self.stored)
        for si, stage in enumerate(self.stages):
            nodes = [k for k in self.computed if self.stage_of[k] == si]
            lines.append(f"if (!skip[{si}]) {{")
            for a in range(nd):
                if stage >> a & 1:
                    lines.append(f"for (int64_t i{a} = 0; i{a} < size[{a}]; i{a}++)")
            lines.append("{")
            for k in nodes:
                lines += self._node(k, si)
                if k in stored:
                    lines += self._store(k)
            lines.append("}}")
        lines.append("}")
        return "\n".join(lines) + "\n"

    # -------------------------------------------------------------------- call
    def __call__(self, args, padded, shape) -> list[tuple]:
        tape = self.tape
        n_buf = tape.n_inputs + len(self.stored)
        L, H, J, U = (np.zeros(n_buf, np.uintp) for _ in range(4))
        inputs = []
        for i, ((lo, hi), p) in enumerate(zip(args, padded)):
            sub = _sub_shape(self.input_masks[i], shape)
            lo, hi = (np.ascontiguousarray(np.broadcast_to(
                np.reshape(v, (1,) * (len(p) - np.ndim(v)) + np.shape(v)), p).reshape(sub))
                for v in (lo, hi))
            inputs.append((lo, hi))
            L[i], H[i] = lo.ctypes.data, hi.ctypes.data
        reuse = self._reusable(inputs)
        skip = np.array([r is not None for r in reuse], np.uint8)
        values = {}
        for k in self.stored:
            earlier = reuse[self.stage_of[k]]
            if earlier is not None:
                values[k] = earlier[k]
            else:
                sub = _sub_shape(self.masks[k], shape)
                values[k] = (np.empty(sub), np.empty(sub),
                             np.zeros(sub, bool) if self.may_j[k] else NO,
                             np.zeros(sub, bool) if self.may_u[k] else NO)
            lo, hi, j, u = values[k]
            b = self.buffer[k]
            L[b], H[b] = lo.ctypes.data, hi.ctypes.data
            J[b] = 0 if j is NO else j.ctypes.data
            U[b] = 0 if u is NO else u.ctypes.data
        size = np.array(shape or (1,), np.int64)
        self.function(size.ctypes.data, L.ctypes.data, H.ctypes.data, J.ctypes.data,
                      U.ctypes.data, skip.ctypes.data)
        for v in values.values():  # callers share these arrays with later calls
            for a in v:
                a.flags.writeable = False
        kept = {k: v for k, v in values.items() if self.stage_cones[self.stage_of[k]] != self.cone}
        self._history = [(inputs, kept)] + self._history[:_HISTORY - 1]
        out = []
        for k in tape.outputs:
            if k in self.constants:
                out.append(output_value(self.constants[k]))
            elif tape.nodes[k].op == ca.OP_INPUT:
                lo, hi = args[tape.nodes[k].input]
                out.append(output_value((lo, hi, NO, NO)))
            else:
                out.append(output_value(values[k]))
        return out

    def _reusable(self, inputs: list) -> list[dict | None]:
        """Per stage, the stored arrays of a recent call whose inputs in the stage's cone equal
        this call's (None if there is none): such a stage is skipped. An abstraction bounds
        slab after slab of rows along axis 0, and what does not depend on axis 0 is computed
        once (the cell boxes and the centres of a slab alternate, hence a short history)."""
        out: list[dict | None] = [None] * len(self.stages)
        for old_inputs, old_values in self._history:
            same = sum(1 << i for i, (new, old) in enumerate(zip(inputs, old_inputs))
                       if all(_same_bits(a, b) for a, b in zip(new, old)))
            for si, cone in enumerate(self.stage_cones):
                if out[si] is None and cone & ~same == 0 and cone != self.cone:
                    out[si] = old_values
        return out


def _integer_exponent(value: tuple | None) -> int | None:
    """The exponent n when a constant exponent is an integer that numpy takes by cases."""
    if value is None:
        return None
    lo, hi = float(value[0]), float(value[1])
    if lo == hi and lo.is_integer() and abs(lo) <= 64:
        return int(lo)
    return None


def _literal(x: object) -> str:
    x = float(x)
    if np.isnan(x):
        return "NAN"
    if np.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return x.hex()


@lru_cache(maxsize=1)
def _header() -> str:
    """certq/native/interval.c with its constants defined from the Python values."""
    consts = {"LIBM_ULPS": float(LIBM_ULPS), "MAXF": float(MAX), "PI_HI": PI_HI,
              "HALF_PI_HI": HALF_PI_HI, "BIG_ANGLE": BIG_ANGLE, "PI": np.pi,
              "HALF_PI": np.pi / 2, "TWO_PI": 2 * np.pi, "SLACK": SLACK}
    defs = "".join(f"#define {k} ({_literal(v)})\n" for k, v in consts.items())
    return defs + native.read_source("interval.c")


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two float arrays hold the same values bit for bit: a stage is reused only for
    inputs it would see exactly (not for -0.0 against 0.0), and the bytes of these small
    arrays compare in a fraction of np.array_equal's time."""
    return a.shape == b.shape and a.tobytes() == b.tobytes()
