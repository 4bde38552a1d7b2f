"""asv_common: the vocabulary every package of asv speaks (the shared leaf).

Controller profiles and their PX4 parameters (``profiles``), the PX4 mode table and the bytewise
parameter codec (``px4``), the one setpoint type and its SET_POSITION_TARGET_LOCAL_NED codec
(``setpoint``), YAML loading with ``file:line: field`` errors (``yamlio``), the world-file schema
(``world``), small math (``mathx``), the MAVLink dialect (``mavlink``) and the shipped configuration
files (``resources``).

It imports nothing of ours (only the standard library, numpy, pyyaml and pymavlink), so every other
package may import it: the companion, the simulator, the planner, the mapper and the bridge.
"""
