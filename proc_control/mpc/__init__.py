"""Linear time-varying MPC on OSQP (seed §7): `MpcController(cfg, model).step(x, reference) -> MpcResult`."""

from proc_control.mpc.controller import DEFAULT_SOLVER_SETTINGS, MpcController, MpcError, MpcResult, MpcStatus

__all__ = ['DEFAULT_SOLVER_SETTINGS', 'MpcController', 'MpcError', 'MpcResult', 'MpcStatus']
