"""Environments: arena geometry, sensors, and physics backends behind one Body interface."""
