"""The built-in controllers over N members at once: each law's batch beside its scalar law,
one module each (``eimc``, ``piv``, ``imc``, ``lqr``, the ``current`` loop, their ``blocks``).

Each batch stacks N designed controllers (each member may have its own gains, orders
permitting), read through their public state, and steps them with the scalar law's arithmetic
in the scalar law's order, element-wise, so each member's command is the scalar controller's
bit for bit.  ``BATCHES`` maps each built-in law to its batch; ``sim.members.batch_controller``
picks one when all members are exactly one built-in type, otherwise one object per member.
"""

from __future__ import annotations

from maglev.controllers.batched.eimc import BatchEIMC
from maglev.controllers.batched.imc import BatchIMC
from maglev.controllers.batched.lqr import BatchLQR
from maglev.controllers.batched.piv import BatchPIV
from maglev.controllers.eimc import EIMC
from maglev.controllers.imc import ConventionalIMC
from maglev.controllers.lqr import LQR
from maglev.controllers.piv import PIV

#: each built-in law's batch
BATCHES: dict[type, type] = {EIMC: BatchEIMC, PIV: BatchPIV, ConventionalIMC: BatchIMC, LQR: BatchLQR}

__all__ = ["BATCHES", "BatchEIMC", "BatchIMC", "BatchLQR", "BatchPIV"]
