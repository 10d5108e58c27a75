"""covert-nmpc: decentralised MPC navigation of a UAV team for covert eavesdropping."""

__version__ = "0.1.0"
