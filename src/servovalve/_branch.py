"""A select whose condition seldom changes, which a single run's loop compiles to a branch.

``rare(cond, a, b)`` is ``a if cond else b``, the select carrying LLVM branch weights that say
``cond`` is almost always false. On an out-of-order CPU LLVM then compiles a scalar select as a
branch: the CPU predicts it and goes on with the predicted value at once, so the comparison is no
longer on the step's dependency chain (a plain select, a masked move, waits for it). The result
is the same value either way (the same operations, only the control flow differs), so it changes
no bit; in a vectorised lane loop the select stays a select. Use it where the condition holds
for long stretches of a run: clamps that bind rarely (end stops, saturations), or a state that
changes only now and then (an edge that opens when the spool crosses its lap); not for a
condition that flips from step to step (a mispredicted branch costs more than the select).
Kept apart from the bench package so that the valve laws can use it without importing it.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["rare"]

#: branch weights (taken, not taken) of a ``rare`` select
_WEIGHTS = (1, 100_000)


@intrinsic
def rare(typingctx, cond, a, b):
    """``a if cond else b`` [a's and b's unit] for a ``cond`` that holds, true or false, for
    long stretches of a run (compiled code only; see the module docstring)."""
    if not isinstance(cond, types.Boolean):
        raise TypeError("rare(cond, a, b): cond must be a bool")
    if not (isinstance(a, types.Float) and isinstance(b, types.Float)):
        raise TypeError("rare(cond, a, b): a and b must be floats")
    ty = typingctx.unify_types(a, b)

    def codegen(context, builder, signature, args):
        c, x, y = args
        x = context.cast(builder, x, signature.args[1], ty)
        y = context.cast(builder, y, signature.args[2], ty)
        s = builder.select(c, x, y)
        mod = builder.module
        s.set_metadata("prof", mod.add_metadata(
            [ir.MetaDataString(mod, "branch_weights"),
             *(ir.Constant(ir.IntType(32), w) for w in _WEIGHTS)]))
        return s

    return ty(cond, a, b), codegen
