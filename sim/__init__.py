"""Simulator: plant (model + bounded buoyancy + disturbances), sensor emulation, scenarios, HIL harness."""
