"""sonia-control: the control process of S.O.N.I.A.'s AUV and its shared core (messages, model, MPC, ...)."""

__version__ = '0.1.0'
