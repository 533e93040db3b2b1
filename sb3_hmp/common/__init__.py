"""Mechanisms shared by the algorithms: component distributions, MPO losses, Retrace replay and targets."""
