"""A CasADi SX tape read once into single-assignment form, ready for interval evaluation.

CasADi's instruction list reuses work slots; :class:`Tape` gives every instruction its own
node id and names its operands by node, so that both interval evaluators (numpy in
:mod:`certq.inclusion.evaluate`, C in :mod:`certq.inclusion.codegen`) read the same program.
While reading, it

* fuses CasADi's ``if_else(c, a, b)``, written ``if_else_zero(c, a) + if_else_zero(!c, b)``,
  into one selection node with operands (c, a, b), so an undecided condition costs the hull of
  the branches and nothing more;
* turns ``sign(x**2 + c)`` with a constant c > 0, which
  :func:`certq.inclusion.forms.differentiable_form` multiplies its constants by, into the
  exact constant 1;
* drops nodes no output needs, and marks the nodes that depend on no input (``constant``):
  their values are the same for every box.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from certq.inclusion.ops import SELECT


@dataclass(frozen=True)
class Node:
    """One operation: CasADi op code (or SELECT), operand node ids, and for inputs the index
    of the scalar input, for constants the value."""

    op: int
    args: tuple[int, ...]
    value: float = 0.0  # the constant of OP_CONST
    input: int = -1  # the scalar input of OP_INPUT


class Tape:
    """The nodes of a one-output SX function, the output nodes and which nodes are constant."""

    def __init__(self, fn: ca.Function) -> None:
        offsets = [0]
        for i in range(fn.n_in()):
            offsets.append(offsets[-1] + fn.nnz_in(i))
        self.n_inputs = offsets[-1]
        nodes: list[Node] = []
        writer: dict[int, int] = {}  # work slot -> node that last wrote it
        outputs: dict[int, int] = {}  # output nonzero -> node
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            ins, outs = fn.instruction_input(k), fn.instruction_output(k)
            if op == ca.OP_OUTPUT:
                outputs[outs[1]] = writer[ins[0]]
                continue
            if op == ca.OP_ASSIGN:
                writer[outs[0]] = writer[ins[0]]
                continue
            if op == ca.OP_CONST:
                node = Node(op, (), value=fn.instruction_constant(k))
            elif op == ca.OP_INPUT:
                node = Node(op, (), input=offsets[ins[0]] + ins[1])
            else:
                node = _simplified(nodes, Node(op, tuple(writer[i] for i in ins)))
            writer[outs[0]] = len(nodes)
            nodes.append(node)
        self.nodes = nodes
        self.outputs = [outputs[t] for t in range(fn.nnz_out(0))]
        self.live = self._live()
        self.constant = self._constant()

    def _live(self) -> list[bool]:
        """Whether some output needs the node."""
        live = [False] * len(self.nodes)
        for k in self.outputs:
            live[k] = True
        for k in range(len(self.nodes) - 1, -1, -1):
            if live[k]:
                for a in self.nodes[k].args:
                    live[a] = True
        return live

    def _constant(self) -> list[bool]:
        """Whether the node depends on no input."""
        const: list[bool] = []
        for node in self.nodes:
            const.append(node.op != ca.OP_INPUT and all(const[a] for a in node.args))
        return const

    def last_use(self) -> list[int]:
        """For each node, the last live node that reads it (outputs count as the end)."""
        last = list(range(len(self.nodes)))
        for k, node in enumerate(self.nodes):
            if self.live[k]:
                for a in node.args:
                    last[a] = k
        for k in self.outputs:
            last[k] = len(self.nodes)
        return last

    def masks(self, input_masks: list[int]) -> list[int]:
        """Per node, the union of ``input_masks`` over the inputs it depends on: with each
        input's bit set of grid axes, the axes the node varies along."""
        out: list[int] = []
        for node in self.nodes:
            if node.op == ca.OP_INPUT:
                out.append(input_masks[node.input])
            else:
                m = 0
                for a in node.args:
                    m |= out[a]
                out.append(m)
        return out


def _simplified(nodes: list[Node], node: Node) -> Node:
    """The fused form of an if_else pair, the constant 1 for an exact sign, else the node."""
    if node.op == ca.OP_ADD:
        first, second = node.args
        pair = _if_else_pair(nodes, first, second) or _if_else_pair(nodes, second, first)
        if pair is not None:
            return Node(SELECT, pair)
    if node.op == ca.OP_SIGN and _is_exact_one(nodes, node.args[0]):
        return Node(ca.OP_CONST, (), value=1.0)
    return node


def _if_else_pair(nodes: list[Node], first: int, second: int) -> tuple[int, int, int] | None:
    """(c, a, b) when ``first`` is if_else_zero(c, a) and ``second`` if_else_zero(!c, b)."""
    f, s = nodes[first], nodes[second]
    if f.op != ca.OP_IF_ELSE_ZERO or s.op != ca.OP_IF_ELSE_ZERO:
        return None
    negation = nodes[s.args[0]]
    if negation.op != ca.OP_NOT or negation.args[0] != f.args[0]:
        return None
    return f.args[0], f.args[1], s.args[1]


def _is_exact_one(nodes: list[Node], k: int) -> bool:
    """Whether node k is sq(input) + c with a constant c > 0: its sign is 1 everywhere."""
    node = nodes[k]
    if node.op != ca.OP_ADD:
        return False
    for sq, c in (node.args, node.args[::-1]):
        if nodes[sq].op == ca.OP_SQ and nodes[c].op == ca.OP_CONST and nodes[c].value > 0 and \
                nodes[nodes[sq].args[0]].op == ca.OP_INPUT:
            return True
    return False
