"""The 5-DOF AUV-R model: kinematics (3), dynamics (4), allocation (6)-(8), thrusters (38)-(42).

The kernels are numba-compiled functions on flat float arrays packed from a
:class:`~auvlog.vehicle.Vehicle` by :func:`auvlog.model.params.pack`; the same kernels
serve the simulator, the controllers' nominal terms, the observers and the fits.
"""

from auvlog.model.allocation import allocation_matrix, misaligned_allocation_matrix
from auvlog.model.params import ModelArrays, pack

__all__ = ["ModelArrays", "allocation_matrix", "misaligned_allocation_matrix", "pack"]
