"""The Primitive Supervisor (the seed's "Low Level Supervisory Control"): types, pure core, asyncio shell.

``from companion.supervisor import PrimitiveSupervisor, PrimitiveStatus, ...``: types.py holds the messages,
core.py the pure per-primitive execution, shell.py the one streaming loop that owns the setpoint stream.
"""

from companion.supervisor.core import Execution, setpoint_of
from companion.supervisor.shell import PrimitiveSupervisor
from companion.supervisor.types import (PrimitiveResult, PrimitiveStatus, Preemption, Progress, StepOutput,
                                        SupervisorConfig)

__all__ = ["Execution", "PrimitiveResult", "PrimitiveStatus", "PrimitiveSupervisor", "Preemption", "Progress",
           "StepOutput", "SupervisorConfig", "setpoint_of"]
