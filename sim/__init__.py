"""Simulated world for cubix-mission: bodies, wires, winches, drones."""
